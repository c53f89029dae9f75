//! Helpers: a real server on port 0 with a real SQLite file, and real WebSocket clients.
#![allow(dead_code)]

use corral_protocol::{ClientMsg, PROTOCOL_VERSION, ServerMsg};
use corral_server::cli::serve::serve;
use corral_server::http::state::ServeConfig;
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tokio::net::TcpStream;
use tokio::sync::oneshot;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

pub struct TestServer {
    pub addr: SocketAddr,
    pub db: PathBuf,
    pub dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl TestServer {
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    pub async fn start_with(f: impl FnOnce(&mut ServeConfig)) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("corral.db");
        // A lab server: the anonymous room API takes condition files (the tests send
        // their own small ones); `hostile.rs` runs the default, shipped-files-only API.
        let mut config = ServeConfig { db: db.clone(), custom_rooms: true, ..ServeConfig::default() };
        f(&mut config);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(serve(listener, config, async move {
            let _ = rx.await;
        }));
        // Wait until it answers.
        for _ in 0..100 {
            if reqwest::get(format!("http://{addr}/healthz")).await.is_ok() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        Self { addr, db, dir, stop: Some(tx), task: Some(task) }
    }

    pub fn http(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    pub fn ws_url(&self) -> String {
        format!("ws://{}/ws", self.addr)
    }

    /// Opens a room; panics unless the server says 201.
    pub async fn open_room(&self, req: serde_json::Value) -> serde_json::Value {
        let resp = reqwest::Client::new().post(self.http("/api/rooms")).json(&req).send().await.unwrap();
        let status = resp.status();
        let body: serde_json::Value = resp.json().await.unwrap();
        assert_eq!(status, 201, "{body}");
        body
    }

    /// Graceful shutdown: waits until every write is committed.
    pub async fn shutdown(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.unwrap().unwrap();
        }
    }

    pub async fn pool(&self) -> sqlx::SqlitePool {
        sqlx::sqlite::SqlitePoolOptions::new()
            .connect_with(sqlx::sqlite::SqliteConnectOptions::new().filename(&self.db))
            .await
            .unwrap()
    }
}

pub fn token(room: &serde_json::Value, herder: usize) -> String {
    room["seats"][herder]["token"].as_str().unwrap().to_string()
}

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

pub struct Client {
    pub ws: Ws,
    pub seq: u32,
}

impl Client {
    pub async fn connect(url: &str) -> Self {
        let (ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
        Self { ws, seq: 0 }
    }

    /// Connects and says hello; returns the client and the server's first answer.
    pub async fn join(url: &str, token: &str) -> (Self, ServerMsg) {
        let mut c = Self::connect(url).await;
        c.send(&ClientMsg::Hello { version: PROTOCOL_VERSION.into(), token: token.into() }).await;
        let first = c.next_msg().await.expect("an answer to hello");
        (c, first)
    }

    pub async fn send(&mut self, m: &ClientMsg) {
        self.ws.send(Message::Text(m.encode().into())).await.unwrap();
    }

    pub async fn send_raw(&mut self, text: &str) {
        self.ws.send(Message::Text(text.to_string().into())).await.unwrap();
    }

    pub async fn input(&mut self, keys: u8, yaw: f64) -> u32 {
        self.seq += 1;
        let seq = self.seq;
        self.send(&ClientMsg::Input { seq, keys, yaw }).await;
        seq
    }

    /// The next server message (pings are answered and skipped); None when closed.
    pub async fn next_msg(&mut self) -> Option<ServerMsg> {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(10), self.ws.next()).await.expect("server went quiet")?;
            let msg = match m {
                Ok(Message::Text(t)) => ServerMsg::decode(&t).unwrap_or_else(|e| panic!("undecodable {t}: {e}")),
                Ok(Message::Binary(b)) => {
                    ServerMsg::decode_binary(&b).unwrap_or_else(|e| panic!("undecodable binary frame: {e}"))
                }
                Ok(Message::Close(_)) | Err(_) => return None,
                Ok(_) => continue,
            };
            if let ServerMsg::Ping { server_time_ms, .. } = msg {
                let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64() * 1e3;
                let _ =
                    self.ws.send(Message::Text(ClientMsg::Pong { server_time_ms, client_time_ms: now }.encode().into())).await;
                continue;
            }
            return Some(msg);
        }
    }

    /// Reads until `f` returns Some (panics after `secs`).
    pub async fn until<T>(&mut self, secs: f64, mut f: impl FnMut(&ServerMsg) -> Option<T>) -> T {
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
        loop {
            assert!(tokio::time::Instant::now() < deadline, "condition not met within {secs} s");
            let m = self.next_msg().await.expect("connection closed while waiting");
            if let Some(t) = f(&m) {
                return t;
            }
        }
    }

    /// Reads until the connection closes; returns the close code and the messages before it.
    pub async fn until_closed(&mut self) -> (Option<CloseCode>, Vec<ServerMsg>) {
        let mut msgs = Vec::new();
        loop {
            let m = tokio::time::timeout(Duration::from_secs(10), self.ws.next()).await.expect("no close within 10 s");
            match m {
                Some(Ok(Message::Text(t))) => msgs.push(ServerMsg::decode(&t).unwrap()),
                Some(Ok(Message::Binary(b))) => msgs.push(ServerMsg::decode_binary(&b).unwrap()),
                Some(Ok(Message::Close(frame))) => return (frame.map(|f| f.code), msgs),
                Some(Ok(_)) => {}
                None | Some(Err(_)) => return (None, msgs),
            }
        }
    }
}

/// A two-player, one-target condition file: the TA starts 10 m from the CZ, herder 0
/// right behind it, herder 1 far away.
pub const TWO_PLAYER_ONE_TA: &str = "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,p2_x,p2_z,p2_ang,t1_x,t1_z
1,test,120,2,0,1,0,19,1,-90,-40,-30,45,10,0.5
2,test,120,2,0,1,0,-19,1,90,40,30,45,-10,0.5
";

/// One player, one target.
pub const ONE_PLAYER_ONE_TA: &str =
    "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z
1,test,300,1,0,1,0,-30,-20,90,30,20
";

/// Creates the admin `lab` and logs in: (session cookie, CSRF token).
pub async fn admin_login(s: &TestServer) -> (String, String) {
    corral_server::cli::admin::create_user(&s.pool().await, "lab", "correct horse battery").await.unwrap();
    let r = reqwest::Client::new()
        .post(s.http("/api/admin/login"))
        .json(&serde_json::json!({ "name": "lab", "password": "correct horse battery" }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let cookie = r.headers()["set-cookie"].to_str().unwrap().split(';').next().unwrap().to_string();
    let csrf = r.json::<serde_json::Value>().await.unwrap()["csrf"].as_str().unwrap().to_string();
    (cookie, csrf)
}

/// A read of an admin route with the session of [`admin_login`]: (status, JSON body or null).
pub async fn admin_get(s: &TestServer, a: &(String, String), path: &str) -> (u16, serde_json::Value) {
    let r = reqwest::Client::new().get(s.http(path)).header("cookie", &a.0).send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap_or_default())
}

/// A change on an admin route with the session of [`admin_login`]: (status, JSON body or null).
pub async fn admin_post(s: &TestServer, a: &(String, String), path: &str, body: serde_json::Value) -> (u16, serde_json::Value) {
    let r = reqwest::Client::new()
        .post(s.http(path))
        .header("cookie", &a.0)
        .header("x-csrf-token", &a.1)
        .json(&body)
        .send()
        .await
        .unwrap();
    (r.status().as_u16(), r.json().await.unwrap_or_default())
}

/// What the log holds of `trial`, read as the store reads it: (ticks, first, last, distinct
/// ticks); (0, -1, -1, 0) if nothing.
pub async fn tick_span(pool: &sqlx::SqlitePool, trial: i64) -> (i64, i64, i64, i64) {
    let ticks = corral_server::db::store::trial_ticks(pool, trial).await.unwrap();
    let distinct: std::collections::BTreeSet<u64> = ticks.iter().map(|t| t.tick).collect();
    let (first, last) = (ticks.first().map_or(-1, |t| t.tick as i64), ticks.last().map_or(-1, |t| t.tick as i64));
    (ticks.len() as i64, first, last, distinct.len() as i64)
}

/// Every tick the log holds (all trials), in trial then tick order.
pub async fn all_ticks(pool: &sqlx::SqlitePool) -> Vec<corral_server::db::store::TickRecord> {
    let trials: Vec<(i64,)> = sqlx::query_as("SELECT id FROM trials ORDER BY id").fetch_all(pool).await.unwrap();
    let mut out = Vec::new();
    for (t,) in trials {
        out.extend(corral_server::db::store::trial_ticks(pool, t).await.unwrap());
    }
    out
}
