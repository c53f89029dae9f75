//! Hostile clients against the real server (default settings unless a test says why):
//! for each attack, the refusal (status and message), the process alive, and a
//! legitimate room ticking through it (p99 lateness under a bound, see
//! [`p99_bound_ms`]) with a complete tick log. See `docs/security.md` for the limits.

use crate::common;

use common::{Client, TestServer, admin_login as admin, admin_post};
use corral_protocol::{ErrorCode, Phase, ServerMsg};
use futures_util::SinkExt;
use serde_json::{Value, json};
use std::net::IpAddr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

/// One hostile test at a time: each measures its legitimate room's lateness, which the
/// other tests' servers would otherwise share two cores with.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The p99 lateness a legitimate room must keep, ms. By default one tick (20 ms: the
/// room never falls a tick behind), which holds on a machine shared with builds; on a
/// quiet machine run with `CORRAL_HOSTILE_P99_MS=2` (the target of docs/security.md).
fn p99_bound_ms() -> f64 {
    std::env::var("CORRAL_HOSTILE_P99_MS").ok().and_then(|v| v.parse().ok()).unwrap_or(20.0)
}

/// The server as shipped: the anonymous room API takes shipped condition files only.
async fn server(f: impl FnOnce(&mut corral_server::http::state::ServeConfig)) -> TestServer {
    TestServer::start_with(|c| {
        c.custom_rooms = false;
        f(c)
    })
    .await
}

fn rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kb: f64 = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap().split_whitespace().nth(1).unwrap().parse().unwrap();
    kb / 1024.0
}

async fn post_from(s: &TestServer, from: Option<IpAddr>, path: &str, body: &Value) -> (u16, Value, reqwest::header::HeaderMap) {
    let c = reqwest::Client::builder().local_address(from).build().unwrap();
    let r = c.post(s.http(path)).json(body).send().await.unwrap();
    let status = r.status().as_u16();
    let headers = r.headers().clone();
    let text = r.text().await.unwrap();
    (status, serde_json::from_str(&text).unwrap_or(Value::String(text)), headers)
}

async fn post(s: &TestServer, path: &str, body: Value) -> (u16, Value) {
    let (code, v, _) = post_from(s, None, path, &body).await;
    (code, v)
}

fn error_of(v: &Value) -> String {
    v["error"].as_str().unwrap_or_default().to_string()
}

/// A legitimate room: two AAs herding a shipped condition, watched by a spectator.
struct Legit {
    id: i64,
    watcher: Client,
}

async fn legit(s: &TestServer) -> Legit {
    let room = s
        .open_room(
            json!({ "kind": "aa-aa", "conditions": "iniExperimentC", "trials": "1", "countdown_s": 0, "time_limit_s": 600 }),
        )
        .await;
    let (watcher, w) = Client::join(&s.ws_url(), room["spectator_token"].as_str().unwrap()).await;
    assert!(matches!(w, ServerMsg::Welcome { herder: None, .. }), "{w:?}");
    Legit { id: room["room_id"].as_i64().unwrap(), watcher }
}

impl Legit {
    /// Alive and ticking on time: the process answers, the room runs, its p99 lateness
    /// is under 2 ms. Returns (ticks, p99 ms).
    async fn check(&mut self, s: &TestServer) -> (u64, f64) {
        assert_eq!(reqwest::get(s.http("/healthz")).await.unwrap().text().await.unwrap(), "ok", "the process is alive");
        let t0 = self
            .watcher
            .until(3.0, |m| match m {
                ServerMsg::Snapshot { tick, phase: Phase::Running, .. } => Some(*tick),
                _ => None,
            })
            .await;
        let t1 = self
            .watcher
            .until(3.0, |m| match m {
                ServerMsg::Snapshot { tick, .. } if *tick >= t0 + 25 => Some(*tick),
                _ => None,
            })
            .await;
        assert!(t1 >= t0 + 25, "the room steps");
        // Lateness over at least 5 s of the room's life (the attack included), so that
        // the p99 is not just the first tick's.
        let mut d: Value = Value::Null;
        for _ in 0..200 {
            d = reqwest::get(s.http(&format!("/api/rooms/{}", self.id))).await.unwrap().json().await.unwrap();
            if d["lateness"]["ticks"].as_u64().unwrap_or(0) >= 250 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert_eq!(d["phase"], "running", "{d}");
        let p99 = d["lateness"]["p99_ms"].as_f64().unwrap();
        let ticks = d["lateness"]["ticks"].as_u64().unwrap();
        eprintln!("legit room {}: {ticks} ticks, p99 lateness {p99:.3} ms, max {:.3} ms", self.id, d["lateness"]["max_ms"]);
        assert!(p99 < p99_bound_ms(), "p99 lateness {p99} ms");
        (ticks, p99)
    }
}

/// After shutdown: every trial of the room has one row per tick stepped, no gaps.
async fn complete_log(s: &TestServer, room: i64) {
    let pool = s.pool().await;
    let trials: Vec<(i64, i64)> =
        sqlx::query_as("SELECT id, ticks FROM trials WHERE room_id = ?").bind(room).fetch_all(&pool).await.unwrap();
    assert!(!trials.is_empty());
    for (id, ticks) in trials {
        let (n, min, max, distinct) = crate::common::tick_span(&pool, id).await;
        assert!(ticks > 0, "the trial ran: {ticks}");
        assert_eq!((n, min, max, distinct), (ticks + 1, 0, ticks, ticks + 1), "trial {id}: complete tick log");
    }
}

/// Item 1: every list, file, name and body is bounded before it is expanded or read.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_are_bounded_before_they_are_expanded() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|_| {}).await;
    let mut room = legit(&s).await;
    let rss0 = rss_mib();
    // The range that used to abort the process (17 GB expanded before its length was checked).
    let t = Instant::now();
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "trials": "0-4294967295" })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("the trial list names 4294967296 trials or more; the limit is 1000"), "{e}");
    assert!(t.elapsed() < Duration::from_millis(500), "refused at once: {:?}", t.elapsed());
    // The one that cost 189 MiB a request, fifty times.
    for _ in 0..50 {
        let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "trials": "1-50000000" })).await;
        assert_eq!(code, 400);
        assert!(error_of(&e).contains("the limit is 1000"), "{e}");
    }
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "trials": "1,".repeat(5000) })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("characters; the limit is 4096"), "{e}");
    // Bodies: 64 KiB here.
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "policy": "x".repeat(100_000) })).await;
    assert_eq!(code, 413, "{e}");
    assert!(error_of(&e).contains("length limit exceeded"), "{e}");
    let (code, e) = post(&s, "/api/participants/x", json!({ "step": "debrief", "comments": "x".repeat(200_000) })).await;
    assert_eq!(code, 413, "{e}");
    // Names: bounded, and never echoed whole.
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "k".repeat(50_000) })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).starts_with("unknown room kind `kkkk") && error_of(&e).len() < 300, "{}", error_of(&e).len());
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "policy": "s".repeat(300) })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("policy has 300 characters; the limit is 256"), "{e}");
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "conditions": "c".repeat(10_000) })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("unknown condition file `cccc") && error_of(&e).len() < 400, "{e}");
    // Condition files are an admin's (or a lab server's) here.
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "solo", "conditions_csv": common::ONE_PLAYER_ONE_TA })).await;
    assert_eq!(code, 403);
    assert!(error_of(&e).contains("condition files (conditions_csv) are sent by admins here"), "{e}");
    let grown = rss_mib() - rss0;
    eprintln!("RSS growth over the bounded requests: {grown:.1} MiB");
    assert!(grown < 64.0, "memory bounded: grew {grown:.1} MiB");
    room.check(&s).await;
    let (rooms,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM rooms").fetch_one(&s.pool().await).await.unwrap();
    assert_eq!(rooms, 1, "none of it opened a room");
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;

    // A lab server takes condition files, bounded too: size, trials, cows, herders.
    let mut s = TestServer::start().await;
    let head = "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang";
    let big = format!("{head},t1_x,t1_z\n{}", "1,test,300,1,0,1,0,-30,-20,90,30,20\n".repeat(9000));
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "solo", "conditions_csv": big })).await;
    assert_eq!(code, 413, "over the 64 KiB body: {e}");
    let rows: String = (1..=1001).map(|i| format!("{i},test,300,1,0,1,0,-30,-20,90,30,20\n")).collect();
    let (code, e) =
        post(&s, "/api/rooms", json!({ "kind": "solo", "conditions_csv": format!("{head},t1_x,t1_z\n{rows}") })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("conditions_csv has 1001 trials; the limit is 1000"), "{e}");
    let cows: String = (1..=65).map(|i| format!(",t{i}_x,t{i}_z")).collect();
    let at: String = (1..=65).map(|i| format!(",{},{}", -40 + i, 30)).collect();
    let (code, e) = post(
        &s,
        "/api/rooms",
        json!({ "kind": "solo", "conditions_csv": format!("{head}{cows}\n1,t,300,1,0,65,0,-30,-20,90{at}\n") }),
    )
    .await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("has 65 targets; the limit is 64"), "{e}");
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "solo", "conditions_csv": common::TWO_PLAYER_ONE_TA })).await;
    assert_eq!(code, 400);
    assert!(error_of(&e).contains("has 2 herder slots but a solo room has 1"), "herders are fixed by the kind: {e}");
    s.shutdown().await;
}

/// Item 2: anonymous rooms name shipped conditions and policies only, never a file;
/// they are capped, and rate-limited per address.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn anonymous_rooms_are_shipped_only_and_capped() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| {
        c.limits.max_anonymous_rooms = 4;
        c.limits.rooms_per_minute = 3;
    })
    .await;
    let mut room = legit(&s).await;
    // Model files: refused before anything is read, with the same words whatever the path.
    let mut answers = Vec::new();
    for path in ["/etc/passwd", "/no/such/file.onnx", "/dev/zero", "/dev/stdin", "models/hs-drl.onnx", "/proc/self/environ"] {
        let t = Instant::now();
        let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa", "policy": format!("onnx:{path}") })).await;
        assert_eq!(code, 403, "{path}: {e}");
        assert!(t.elapsed() < Duration::from_millis(500), "{path}: {:?}", t.elapsed());
        answers.push(error_of(&e));
    }
    assert!(answers.iter().all(|a| *a == answers[0]), "the answers reveal nothing about the file system: {answers:?}");
    assert!(answers[0].contains("model files are named by an admin"), "{}", answers[0]);
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa-aa", "policy": "sca,onnx:/etc/passwd" })).await;
    assert_eq!((code, error_of(&e)), (403, answers[0].clone()));
    // Shipped conditions and policies open (2 more rooms: 3 a minute from one address).
    let (code, r) =
        post(&s, "/api/rooms", json!({ "kind": "aa", "policy": "onnx:hs-drl", "trials": "1", "countdown_s": 0 })).await;
    assert_eq!(code, 201, "{r}");
    let (code, r) = post(&s, "/api/rooms", json!({ "kind": "solo", "conditions": "iniExperimentB" })).await;
    assert_eq!(code, 201, "{r}");
    let (code, e, h) = post_from(&s, None, "/api/rooms", &json!({ "kind": "solo" })).await;
    assert_eq!(code, 429, "{e}");
    assert!(error_of(&e).contains("at most 3 rooms a minute from one address"), "{e}");
    assert!(h.get("retry-after").is_some());
    // Another address has its own budget, until the cap on anonymous rooms (4) is reached.
    let other: IpAddr = "127.0.0.2".parse().unwrap();
    let (code, r, _) = post_from(&s, Some(other), "/api/rooms", &json!({ "kind": "solo" })).await;
    assert_eq!(code, 201, "{r}");
    let (code, e, _) = post_from(&s, Some(other), "/api/rooms", &json!({ "kind": "solo" })).await;
    assert_eq!(code, 429, "{e}");
    assert!(error_of(&e).contains("4 anonymous rooms are open, the limit is 4"), "{e}");
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;

    // An admin may name a model file: read on a blocking thread, bounded, a regular file only.
    let mut s = server(|_| {}).await;
    let a = admin(&s).await;
    let (code, r) = admin_post(
        &s,
        &a,
        "/api/admin/rooms",
        json!({ "kind": "aa-aa", "conditions": "iniExperimentC", "trials": "1", "countdown_s": 0, "time_limit_s": 600 }),
    )
    .await;
    assert_eq!(code, 201, "{r}");
    let (watcher, _) = Client::join(&s.ws_url(), r["spectator_token"].as_str().unwrap()).await;
    let mut room = Legit { id: r["room_id"].as_i64().unwrap(), watcher };
    for dev in ["/dev/zero", "/dev/stdin", "/dev/urandom"] {
        let t = Instant::now();
        let (code, e) = admin_post(&s, &a, "/api/admin/rooms", json!({ "kind": "aa", "policy": format!("onnx:{dev}") })).await;
        assert_eq!(code, 400, "{e}");
        assert!(error_of(&e).contains("not a regular file"), "{e}");
        assert!(t.elapsed() < Duration::from_secs(1), "{dev}: {:?}", t.elapsed());
    }
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
}

/// Item 2: `--closed-rooms` is a study deployment: no anonymous rooms, and the flow
/// enters only an admin's studies (no bare `/join`, no demo study).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn closed_rooms_close_the_flow_too() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| {
        c.open_rooms = false;
        c.demo_study = true; // even with a demo study in the database
    })
    .await;
    let (code, e) = post(&s, "/api/rooms", json!({ "kind": "aa" })).await;
    assert_eq!(code, 403, "{e}");
    let nr = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    for link in ["/join", "/join?PROLIFIC_PID=abc", "/join?study=1"] {
        let r = nr.get(s.http(link)).send().await.unwrap();
        assert_eq!(r.status(), 403, "{link}");
        assert_eq!(r.json::<Value>().await.unwrap()["error"], "this server runs studies only: use the link your study gave you");
    }
    let a = admin(&s).await;
    let (code, st) = admin_post(&s, &a, "/api/admin/studies", json!({ "file": "human-aa.toml" })).await;
    assert_eq!(code, 201);
    let r = nr.get(s.http(st["link"].as_str().unwrap())).send().await.unwrap();
    assert_eq!(r.status(), 303, "an admin's study link works");
    let (rooms,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM rooms").fetch_one(&s.pool().await).await.unwrap();
    assert_eq!(rooms, 0, "nothing anonymous opened a room");
    s.shutdown().await;
}

/// Item 3: a client that sends nothing, or half a request, is closed after the
/// header-read timeout; and shutdown finishes within its deadline whatever clients do.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slowloris_is_cut_and_shutdown_has_a_deadline() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| {
        c.limits.header_read_timeout_s = 1.0;
        c.limits.shutdown_deadline_s = 2.0;
        c.limits.connections_per_address = 8;
    })
    .await;
    let mut room = legit(&s).await;
    let mut sockets = Vec::new();
    for half in ["", "G", "GET /healthz HTTP/1.1\r\nHost: x\r\n"] {
        let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
        tcp.write_all(half.as_bytes()).await.unwrap();
        sockets.push((half, tcp, Instant::now()));
    }
    for (half, tcp, t0) in &mut sockets {
        let mut buf = [0u8; 512];
        let n = tokio::time::timeout(Duration::from_secs(5), tcp.read(&mut buf)).await.expect("closed within 5 s").unwrap_or(0);
        let waited = t0.elapsed();
        let answer = String::from_utf8_lossy(&buf[..n]).to_string();
        assert!(n == 0 || answer.starts_with("HTTP/1.1 408"), "{half:?}: {answer}");
        assert!(waited >= Duration::from_millis(900) && waited < Duration::from_secs(3), "{half:?} closed after {waited:?}");
    }
    // At most 8 connections from one address (here): the ninth is closed at once, other
    // addresses are not affected, and a place comes back when a connection ends.
    let from = |ip: &str| {
        let ip: std::net::Ipv4Addr = ip.parse().unwrap();
        let addr = s.addr;
        async move {
            let sock = tokio::net::TcpSocket::new_v4().unwrap();
            sock.bind(std::net::SocketAddr::from((ip, 0))).unwrap();
            sock.connect(addr).await.unwrap()
        }
    };
    let mut eight = Vec::new();
    for _ in 0..8 {
        eight.push(from("127.0.0.9").await);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut ninth = from("127.0.0.9").await;
    let mut buf = [0u8; 64];
    let n = tokio::time::timeout(Duration::from_millis(500), ninth.read(&mut buf)).await.expect("closed at once").unwrap_or(0);
    assert_eq!(n, 0, "the ninth connection from one address is closed");
    assert_eq!(reqwest::get(s.http("/healthz")).await.unwrap().status(), 200, "another address is served");
    drop(eight.pop());
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut again = from("127.0.0.9").await;
    again.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").await.unwrap();
    let n = tokio::time::timeout(Duration::from_millis(900), again.read(&mut buf)).await.expect("an answer").unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"), "a place came back");
    drop(eight);
    room.check(&s).await;
    // Shutdown with a stalled socket, a half-sent request and a WebSocket that never
    // answers the close: done within the deadline, the open trial interrupted and written.
    let _stalled = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    let mut half = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    half.write_all(b"POST /api/rooms HTTP/1.1\r\nHost: x\r\nContent-Length: 1000\r\n\r\n{").await.unwrap();
    let deaf = room.watcher; // never read again
    let t = Instant::now();
    s.shutdown().await;
    let took = t.elapsed();
    eprintln!("shutdown took {took:?}");
    assert!(took < Duration::from_secs(6), "shutdown took {took:?}");
    drop(deaf);
    complete_log(&s, room.id).await;
    let (outcome, reason): (String, String) = sqlx::query_as("SELECT outcome, end_reason FROM trials WHERE room_id = ?")
        .bind(room.id)
        .fetch_one(&s.pool().await)
        .await
        .unwrap();
    assert_eq!((outcome.as_str(), reason.as_str()), ("interrupted", "server_shutdown"));
}

/// Item 4: lobbies nobody joins and rooms nobody watches end; finished rooms close their
/// sockets and free their tokens; spectators are capped; the demo page prints no token.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rooms_end_close_and_forget() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| {
        c.limits.room_idle_s = 1.0;
        c.limits.finished_room_keep_s = 1.5;
        c.limits.spectators_per_token = 2;
        c.limits.demo_viewers = 2;
        c.demo_room = true;
    })
    .await;
    let mut room = legit(&s).await;
    let lobby = s.open_room(json!({ "kind": "human-human" })).await;
    let unwatched = s.open_room(json!({ "kind": "aa-aa", "countdown_s": 0 })).await;
    let detail = |id: &Value| {
        let url = s.http(&format!("/api/rooms/{id}"));
        async move {
            let r = reqwest::get(url).await.unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    tokio::time::sleep(Duration::from_millis(1400)).await;
    let (_, l) = detail(&lobby["room_id"]).await;
    assert_eq!(
        (l["finished"].as_bool(), l["end_reason"].as_str()),
        (Some(true), Some("lobby_timeout")),
        "a lobby nobody joins ends: {l}"
    );
    let (_, u) = detail(&unwatched["room_id"]).await;
    assert_eq!(u["end_reason"], "abandoned", "an anonymous room nobody watches ends: {u}");
    // Spectators are capped per token.
    let short =
        s.open_room(json!({ "kind": "aa", "trials": "1", "countdown_s": 0, "time_limit_s": 0.5, "inter_trial_s": 0 })).await;
    let (mut a, _) = Client::join(&s.ws_url(), short["spectator_token"].as_str().unwrap()).await;
    let (mut b, _) = Client::join(&s.ws_url(), short["spectator_token"].as_str().unwrap()).await;
    let (mut c, first) = Client::join(&s.ws_url(), short["spectator_token"].as_str().unwrap()).await;
    assert!(
        matches!(&first, ServerMsg::Error { code: ErrorCode::TokenInUse, fatal: true, message, .. } if message.contains("has 2 connections, its limit")),
        "{first:?}"
    );
    assert_eq!(c.until_closed().await.0, Some(CloseCode::Policy));
    // The finished room closes its sockets (1000) after its last word.
    for w in [&mut a, &mut b] {
        let (code, msgs) = w.until_closed().await;
        assert_eq!(code, Some(CloseCode::Normal));
        assert!(msgs.iter().any(|m| matches!(m, ServerMsg::PhaseChanged { phase: Phase::Finished, .. })), "{msgs:?}");
    }
    // Soon after, finished rooms are forgotten, their tokens too.
    tokio::time::sleep(Duration::from_millis(3200)).await;
    for r in [&lobby, &unwatched, &short] {
        let (code, _) = detail(&r["room_id"]).await;
        assert_eq!(code, 404, "{r}");
    }
    let (mut gone, first) = Client::join(&s.ws_url(), &common::token(&lobby, 0)).await;
    assert!(matches!(first, ServerMsg::Error { code: ErrorCode::UnknownToken, .. }), "{first:?}");
    gone.until_closed().await;
    // The demo page names the public view, not the room's spectator token; the view is capped.
    let page = reqwest::get(s.http("/demo")).await.unwrap().text().await.unwrap();
    assert!(page.contains("const token = \"demo\""), "the public view");
    let hex32 = page.as_bytes().windows(32).any(|w| w.iter().all(u8::is_ascii_hexdigit));
    assert!(!hex32, "no token on the public page");
    let (_v1, w1) = Client::join(&s.ws_url(), "demo").await;
    assert!(matches!(w1, ServerMsg::Welcome { herder: None, .. }), "{w1:?}");
    let (mut v2, _) = Client::join(&s.ws_url(), "demo").await;
    v2.input(1, 0.0).await;
    v2.until(2.0, |m| matches!(m, ServerMsg::Error { code: ErrorCode::NotASeat, .. }).then_some(())).await; // read-only
    let (_v3, w3) = Client::join(&s.ws_url(), "demo").await;
    assert!(
        matches!(&w3, ServerMsg::Error { code: ErrorCode::TokenInUse, message, .. } if message.contains("2 viewers")),
        "{w3:?}"
    );
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
}

/// Item 5: login limits per (address, name) and per address; a stranger cannot lock an
/// admin out; concurrent guesses stay within the budget; unknown names cost the same;
/// argon2 off the I/O threads; names bounded; `Secure` behind HTTPS.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn logins_are_limited_without_locking_admins_out() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| c.public_url = Some("https://corral.example.org".into())).await;
    let mut room = legit(&s).await;
    corral_server::cli::admin::create_user(&s.pool().await, "lab", "correct horse battery").await.unwrap();
    let login = |from: &'static str, name: String, pw: &'static str| {
        let url = s.http("/api/admin/login");
        async move {
            let c = reqwest::Client::builder().local_address(from.parse::<IpAddr>().unwrap()).build().unwrap();
            let t = Instant::now();
            let r = c.post(url).json(&json!({ "name": name, "password": pw })).send().await.unwrap();
            let status = r.status().as_u16();
            let cookie = r.headers().get("set-cookie").map(|v| v.to_str().unwrap().to_string());
            let body: Value = r.json().await.unwrap_or_default();
            (status, error_of(&body), cookie, t.elapsed())
        }
    };
    // A stranger hammers the admin's name: they are stopped, the admin is not.
    let mut codes = Vec::new();
    for _ in 0..8 {
        codes.push(login("127.0.0.2", "lab".into(), "guess-guess").await.0);
    }
    assert_eq!(codes, [401, 401, 401, 401, 401, 429, 429, 429]);
    let (code, e, cookie, _) = login("127.0.0.1", "lab".into(), "correct horse battery").await;
    assert_eq!(code, 200, "{e}");
    assert!(cookie.unwrap().contains("Secure"), "Secure behind an https public URL");
    // Thirty guesses at once from one address: the budget holds (check and record in one step).
    let burst: Vec<_> = (0..30).map(|_| tokio::spawn(login("127.0.0.3", "lab".into(), "guess-guess"))).collect();
    let t = Instant::now();
    let mut health_ms = Vec::new();
    while t.elapsed() < Duration::from_millis(600) {
        let h = Instant::now();
        reqwest::get(s.http("/healthz")).await.unwrap();
        health_ms.push(h.elapsed().as_secs_f64() * 1e3);
    }
    let mut results = Vec::new();
    for b in burst {
        results.push(b.await.unwrap());
    }
    let wrong = results.iter().filter(|r| r.0 == 401).count();
    let limited = results.iter().filter(|r| r.0 == 429).count();
    assert_eq!((wrong, limited), (5, 25), "{:?}", results.iter().map(|r| r.0).collect::<Vec<_>>());
    assert!(results.iter().filter(|r| r.0 == 429).all(|r| r.1 == "too many failed logins for this name; wait five minutes"));
    health_ms.sort_by(f64::total_cmp);
    let worst = health_ms.last().copied().unwrap_or(0.0);
    eprintln!("/healthz during the login burst: {} answers, worst {worst:.1} ms", health_ms.len());
    assert!(worst < 250.0, "argon2 stays off the I/O threads: /healthz took {worst} ms");
    // Other names from the same address: the per-address budget (20) stops a name sweep.
    let mut last = 0;
    for i in 0..21 {
        last = login("127.0.0.4", format!("user{i}"), "guess-guess").await.0;
    }
    assert_eq!(last, 429);
    assert_eq!(
        login("127.0.0.4", "other".into(), "guess-guess").await.1,
        "too many failed logins from this address; wait five minutes"
    );
    // Unknown names take as long as known ones (both verify an argon2 hash; before, an
    // unknown name answered at once). Interleaved; the fastest of five of each (the
    // least disturbed by other work on the machine).
    let mut known = Vec::new();
    let mut unknown = Vec::new();
    for i in 0..5 {
        unknown.push(login("127.0.0.6", format!("nobody{i}"), "guess-guess").await.3.as_secs_f64());
        known.push(login("127.0.0.5", "lab".into(), "guess-guess").await.3.as_secs_f64());
    }
    known.sort_by(f64::total_cmp);
    unknown.sort_by(f64::total_cmp);
    let (k, u) = (known[0], unknown[0]);
    eprintln!(
        "login time: known name {:.1} ms, unknown name {:.1} ms (fastest of 5; medians {:.1} and {:.1} ms)",
        k * 1e3,
        u * 1e3,
        known[2] * 1e3,
        unknown[2] * 1e3
    );
    assert!(u > k / 3.0 && u < 3.0 * k, "known {k} s, unknown {u} s");
    // A 1 MiB name is refused and not stored.
    let (code, e, _, _) = login("127.0.0.7", "n".repeat(1 << 20), "x").await;
    assert_eq!(code, 400);
    assert!(e.contains("names are at most 64 characters"), "{e}");
    let (longest,): (i64,) =
        sqlx::query_as("SELECT COALESCE(MAX(LENGTH(detail)), 0) FROM audit_log").fetch_one(&s.pool().await).await.unwrap();
    assert!(longest < 500, "audit rows stay small: {longest}");
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
    // Without an https public URL the cookie is not marked Secure (plain-HTTP labs).
    let mut s = server(|_| {}).await;
    corral_server::cli::admin::create_user(&s.pool().await, "lab", "correct horse battery").await.unwrap();
    let r = reqwest::Client::new()
        .post(s.http("/api/admin/login"))
        .json(&json!({ "name": "lab", "password": "correct horse battery" }))
        .send()
        .await
        .unwrap();
    assert!(!r.headers()["set-cookie"].to_str().unwrap().contains("Secure"));
    s.shutdown().await;
}

async fn join(s: &TestServer, link: &str) -> Result<String, (u16, String)> {
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = c.get(s.http(link)).send().await.unwrap();
    if r.status() != 303 {
        return Err((r.status().as_u16(), r.json::<Value>().await.unwrap()["error"].as_str().unwrap_or("").to_string()));
    }
    Ok(r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string())
}

async fn step(s: &TestServer, p: &str, body: Value) -> (u16, Value) {
    post(s, &format!("/api/participants/{p}"), body).await
}

/// Item 6: page loads take no place and burn no assignment; places count participants
/// who consented and have not timed out; returning Prolific participants get their own
/// record in every tab, even once the slot is full; `/join` is rate-limited.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn study_links_count_places_not_page_loads() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|c| {
        c.limits.participant_timeout_s = 2.0;
        c.limits.joins_per_minute = 25;
    })
    .await;
    let mut room = legit(&s).await;
    let a = admin(&s).await;
    let (_, st) = admin_post(&s, &a, "/api/admin/studies", json!({ "file": "human-aa.toml" })).await;
    let id = st["study_id"].as_i64().unwrap();
    let (_, slot) =
        admin_post(&s, &a, &format!("/api/admin/studies/{id}/slots"), json!({ "duration_s": 3600, "capacity": 2 })).await;
    let link = slot["link"].as_str().unwrap().to_string();
    // Ten page loads of a 2-place slot, and bare study links: nothing is taken.
    let mut loads = Vec::new();
    for _ in 0..10 {
        loads.push(join(&s, &link).await.unwrap());
    }
    for _ in 0..3 {
        join(&s, &format!("/join?study={id}")).await.unwrap();
    }
    let d: Value = reqwest::Client::new()
        .get(s.http(&format!("/api/admin/studies/{id}")))
        .header("cookie", &a.0)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(d["assignments"].as_array().unwrap().len(), 0, "no assignment burnt by page loads");
    // A Prolific participant and one more take the two places at consent.
    let pro = format!("{link}&PROLIFIC_PID=p0001&STUDY_ID=pro&SESSION_ID=s1");
    let tab1 = join(&s, &pro).await.unwrap();
    assert_eq!(step(&s, &tab1, json!({ "step": "consent", "agree": true })).await.0, 200);
    assert_eq!(step(&s, &loads[0], json!({ "step": "consent", "agree": true })).await.0, 200);
    let (code, e) = step(&s, &loads[1], json!({ "step": "consent", "agree": true })).await;
    assert_eq!((code, error_of(&e).as_str()), (403, "this session is full"));
    assert_eq!(join(&s, &link).await.unwrap_err(), (403, "this session is full".into()));
    // The Prolific participant comes back (a second tab): their own record, both tabs live.
    let tab2 = join(&s, &pro).await.expect("a returning participant is let in when the slot is full");
    assert_ne!(tab1, tab2);
    for t in [&tab1, &tab2] {
        let v: Value = reqwest::get(s.http(&format!("/api/participants/{t}"))).await.unwrap().json().await.unwrap();
        assert_eq!(v["step"], "demographics", "{v}");
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM participants WHERE prolific_pid = 'p0001'")
        .fetch_one(&s.pool().await)
        .await
        .unwrap();
    assert_eq!(n, 1, "one record");
    // A browser that opens the same link again (its cookie) gets its own record back,
    // full slot or not; a stranger's browser does not.
    let nr = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = nr.get(s.http(&link)).header("cookie", format!("corral_join={}", loads[0])).send().await.unwrap();
    assert_eq!(r.status(), 303);
    assert_eq!(r.headers()["location"].to_str().unwrap(), format!("/p/{}", loads[0]));
    let r = nr.get(s.http(&link)).header("cookie", "corral_join=0123456789abcdef0123456789abcdef").send().await.unwrap();
    assert_eq!(r.status(), 403, "a made-up cookie is a new arrival, and the slot is full");
    // A consented participant who vanishes frees the place after the timeout.
    tokio::time::sleep(Duration::from_millis(2300)).await;
    let (code, e) = step(&s, &loads[1], json!({ "step": "consent", "agree": true })).await;
    assert_eq!(code, 200, "{e}");
    // /join: at most 25 a minute from one address (10 + 3 + 2 + 1 so far, and one full).
    let mut last = Ok(String::new());
    for _ in 0..10 {
        last = join(&s, &format!("/join?study={id}")).await;
    }
    let (code, msg) = last.unwrap_err();
    assert_eq!(code, 429);
    assert!(msg.contains("at most 25 arrivals a minute from one address"), "{msg}");
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
}

/// Item 7: seat tokens are stored hashed only; binary frames count against the rate
/// limit; oversized frames get `frame_too_large`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn seats_are_hashed_and_every_frame_is_answered() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|_| {}).await;
    let mut room = legit(&s).await;
    // A participant reaches the practice: their seat token is nowhere in the database.
    let p = join(&s, "/join").await.unwrap();
    for body in [
        json!({ "step": "consent", "agree": true }),
        json!({ "step": "demographics", "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" }),
        json!({ "step": "instructions" }),
    ] {
        assert_eq!(step(&s, &p, body).await.0, 200);
    }
    let (_, v) = step(&s, &p, json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true })).await;
    let seat = v["seat_token"].as_str().unwrap().to_string();
    let (seat_client, w) = Client::join(&s.ws_url(), &seat).await;
    assert!(matches!(w, ServerMsg::Welcome { herder: Some(0), .. }), "{w:?}");
    let v2: Value = reqwest::get(s.http(&format!("/api/participants/{p}"))).await.unwrap().json().await.unwrap();
    assert_eq!(v2["seat_token"], seat.as_str(), "a reload gets the same seat back");
    let pool = s.pool().await;
    let (plain, hashed): (Option<String>, Option<String>) =
        sqlx::query_as("SELECT seat_token, seat_token_hash FROM participants").fetch_one(&pool).await.unwrap();
    use sha2::Digest;
    assert_eq!((plain, hashed), (None, Some(hex::encode(sha2::Sha256::digest(seat.as_bytes())))));
    drop(seat_client);

    // Binary frames are rate-limited like text: throttled, then closed.
    let token = {
        let r = s.open_room(json!({ "kind": "aa", "countdown_s": 0 })).await;
        r["spectator_token"].as_str().unwrap().to_string()
    };
    let (mut f, _) = Client::join(&s.ws_url(), &token).await;
    for _ in 0..1000 {
        if f.ws.send(Message::Binary(vec![7u8; 16].into())).await.is_err() {
            break;
        }
    }
    let (code, msgs) = f.until_closed().await;
    assert_eq!(code, Some(CloseCode::Policy));
    assert!(
        msgs.iter().any(|m| matches!(m, ServerMsg::Error { code: ErrorCode::RateLimited, fatal: true, .. })),
        "closed for flooding"
    );
    // A 10 KiB frame (text or binary: over the protocol's 4 KiB, under the transport's
    // 16 KiB) gets the documented error, then 1008.
    for big in [Message::Text("x".repeat(10 * 1024).into()), Message::Binary(vec![0u8; 10 * 1024].into())] {
        let (mut c, _) = Client::join(&s.ws_url(), &token).await;
        c.ws.send(big).await.unwrap();
        let (code, msgs) = c.until_closed().await;
        assert_eq!(code, Some(CloseCode::Policy));
        assert!(
            msgs.iter().any(|m| matches!(m, ServerMsg::Error { code: ErrorCode::FrameTooLarge, fatal: true, message, .. } if message.contains("10240 bytes; the limit is 4096"))),
            "{msgs:?}"
        );
    }
    // A 100 KiB one is over the transport's limit: the connection is closed at its header
    // (1009 where the close frame gets through), nothing of it buffered.
    for big in [Message::Text("x".repeat(100 * 1024).into()), Message::Binary(vec![0u8; 100 * 1024].into())] {
        let (mut c, _) = Client::join(&s.ws_url(), &token).await;
        let _ = c.ws.send(big).await;
        let (code, _) = c.until_closed().await;
        assert!(matches!(code, None | Some(CloseCode::Size)), "{code:?}");
    }
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
    let pool = s.pool().await;
    let (seats,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM seats WHERE token_hash = ?")
        .bind(hex::encode(sha2::Sha256::digest(seat.as_bytes())))
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(seats, 1, "the seat is logged by its hash");
}

/// Half-sent WebSocket frames cost kilobytes, not megabytes: 256 connections, each
/// sending the header of a 1 MiB frame and its first 256 KiB, are cut when the header
/// names the length (the transport's limit is 16 KiB), and the server's memory barely
/// moves; the legitimate room ticks on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_sent_frames_hold_kilobytes() {
    let _serial = SERIAL.lock().await;
    // More connections than one address may hold by default (128): the budget is what
    // is measured here, not the per-address cap.
    let mut s = server(|c| c.limits.connections_per_address = 1024).await;
    let mut room = legit(&s).await;
    let rss0 = rss_mib();
    let mut conns = Vec::new();
    for i in 0..256u32 {
        let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
        tcp.write_all(
            b"GET /ws HTTP/1.1\r\nHost: corral\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
              Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        )
        .await
        .unwrap();
        let mut head = Vec::new();
        let mut b = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            tcp.read_exact(&mut b).await.unwrap();
            head.push(b[0]);
        }
        assert!(head.starts_with(b"HTTP/1.1 101"), "connection {i}: {}", String::from_utf8_lossy(&head));
        // A masked text frame of 1 MiB (64-bit length), and a quarter of its payload.
        let mut frame = vec![0x81, 0x80 | 127];
        frame.extend_from_slice(&(1u64 << 20).to_be_bytes());
        frame.extend_from_slice(&[1, 2, 3, 4]);
        frame.extend(std::iter::repeat_n(b'x', 256 * 1024));
        // The server may close before taking it all: that is the point.
        let _ = tokio::time::timeout(Duration::from_millis(200), tcp.write_all(&frame)).await;
        conns.push(tcp);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let grown = rss_mib() - rss0;
    eprintln!("RSS growth with 256 half-sent 1 MiB frames: {grown:.1} MiB");
    assert!(grown < 64.0, "256 half-sent frames grew the server by {grown:.1} MiB");
    // Every one of them is closed by the server (1009, or the connection cut).
    for (i, mut tcp) in conns.into_iter().enumerate() {
        let mut buf = vec![0u8; 64 * 1024];
        let closed = tokio::time::timeout(Duration::from_secs(5), async {
            loop {
                match tcp.read(&mut buf).await {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
            }
        })
        .await;
        assert!(closed.is_ok(), "connection {i} is still open");
    }
    room.check(&s).await;
    drop(room.watcher);
    s.shutdown().await;
    complete_log(&s, room.id).await;
}

/// An oversized body gets 413 on every route, and the client reads the answer (no
/// connection reset): 3 MiB is over both limits (64 KiB, the admin's 2 MiB).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_body_is_413_on_every_route() {
    let _serial = SERIAL.lock().await;
    let mut s = server(|_| {}).await;
    let a = admin(&s).await;
    let big = format!("{{\"x\": \"{}\"}}", "y".repeat(3 << 20));
    for path in [
        "/api/rooms",
        "/api/participants/0123456789abcdef0123456789abcdef",
        "/api/admin/login",
        "/api/admin/logout",
        "/api/admin/rooms",
        "/api/admin/studies",
        "/api/admin/studies/1/slots",
        "/join",
        "/healthz",
        "/no/such/page",
    ] {
        for cookie in [None, Some(&a.0)] {
            let mut req = reqwest::Client::new().post(s.http(path)).header("content-type", "application/json").body(big.clone());
            if let Some(c) = cookie {
                req = req.header("cookie", c).header("x-csrf-token", &a.1);
            }
            let r = req.send().await.unwrap_or_else(|e| panic!("{path}: no answer ({e})"));
            assert_eq!(r.status().as_u16(), 413, "{path}");
            let v: Value = r.json().await.unwrap();
            assert!(error_of(&v).contains("the limit here is"), "{path}: {v}");
        }
    }
    // Under the limit, the same routes answer as before.
    let (code, _) = post(&s, "/api/rooms", json!({ "kind": "nope" })).await;
    assert_eq!(code, 400);
    s.shutdown().await;
}
