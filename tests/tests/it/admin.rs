//! Admin routes: refused without a login, without the CSRF token, with a participant's
//! token; allowed with a session; login rate limited; everything audited.

use crate::common;

use common::TestServer;
use serde_json::{Value, json};

const ROUTES_GET: [&str; 9] = [
    "/api/admin/me",
    "/api/admin/models",
    "/api/admin/rooms",
    "/api/admin/trials",
    "/api/admin/trials/1",
    "/api/admin/participants",
    "/api/admin/audit",
    "/api/admin/studies",
    "/api/admin/studies/1",
];

struct Admin {
    cookie: String,
    csrf: String,
}

async fn login(s: &TestServer, name: &str, password: &str) -> Result<Admin, (u16, String)> {
    let r = reqwest::Client::new()
        .post(s.http("/api/admin/login"))
        .json(&json!({ "name": name, "password": password }))
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let set_cookie = r.headers().get("set-cookie").map(|v| v.to_str().unwrap().to_string());
    let body: Value = r.json().await.unwrap();
    if status != 200 {
        return Err((status, body["error"].as_str().unwrap_or("").to_string()));
    }
    let sc = set_cookie.unwrap();
    assert!(sc.contains("HttpOnly") && sc.contains("SameSite=Strict") && sc.contains("Path=/"), "{sc}");
    Ok(Admin { cookie: sc.split(';').next().unwrap().to_string(), csrf: body["csrf"].as_str().unwrap().to_string() })
}

async fn get(s: &TestServer, path: &str, cookie: Option<&str>) -> (u16, reqwest::Response) {
    let mut r = reqwest::Client::new().get(s.http(path));
    if let Some(c) = cookie {
        r = r.header("cookie", c);
    }
    let resp = r.send().await.unwrap();
    (resp.status().as_u16(), resp)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn admin_routes_need_a_login_and_changes_need_the_csrf_token() {
    let mut s = TestServer::start().await;
    let pool = s.pool().await;
    corral_server::cli::admin::create_user(&pool, "lab", "correct horse battery").await.unwrap();
    assert!(corral_server::cli::admin::create_user(&pool, "x", "short").await.is_err(), "short passwords refused");

    // No login: every admin route is refused, reads and changes alike.
    for path in ROUTES_GET.iter().chain(&["/api/admin/export?format=tidy"]) {
        let (code, _) = get(&s, path, None).await;
        assert_eq!(code, 401, "{path}");
    }
    let c = reqwest::Client::new();
    for path in [
        "/api/admin/rooms",
        "/api/admin/logout",
        "/api/admin/studies",
        "/api/admin/studies/1/slots",
        "/api/admin/rooms/1/end",
        "/api/admin/rooms/1/message",
    ] {
        let r = c.post(s.http(path)).json(&json!({ "kind": "aa-aa" })).send().await.unwrap();
        assert_eq!(r.status(), 401, "{path}");
    }
    // A participant's token opens nothing on the admin side.
    let r = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
        .get(s.http("/join"))
        .send()
        .await
        .unwrap();
    let ptoken = r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string();
    for cookie in [format!("corral_admin={ptoken}"), format!("corral_participant={ptoken}")] {
        let (code, _) = get(&s, "/api/admin/participants", Some(&cookie)).await;
        assert_eq!(code, 401);
    }
    let r = c
        .get(s.http(&format!("/api/admin/participants?token={ptoken}")))
        .header("authorization", format!("Bearer {ptoken}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);

    // Wrong passwords, then the rate limit.
    assert_eq!(login(&s, "lab", "wrong").await.err().unwrap().0, 401);
    assert_eq!(login(&s, "nobody", "whatever-long").await.err().unwrap().0, 401);
    let a = login(&s, "lab", "correct horse battery").await.unwrap();

    // Logged in: reads work.
    for path in ROUTES_GET {
        let (code, _) = get(&s, path, Some(&a.cookie)).await;
        assert!(code == 200 || (path.ends_with("/1") && code == 404), "{path}: {code}");
    }
    // The shipped models, with their cards, for choosing AA conditions.
    let (_, r) = get(&s, "/api/admin/models", Some(&a.cookie)).await;
    let models: Vec<Value> = r.json().await.unwrap();
    let names: Vec<&str> = models.iter().map(|m| m["policy"].as_str().unwrap()).collect();
    assert_eq!(names, ["onnx:hs-drl", "onnx:sp-drl"]);
    // The shipped models are the event-decision ones (`corral-obs-v2`), their cards naming the file.
    use corral_sim::observation::v2;
    assert!(
        models.iter().all(|m| m["card"]["sha256"] == m["sha256"]
            && m["card"]["observation"]["version"] == v2::LAYOUT_VERSION
            && m["card"]["observation"]["dim"] == v2::OBS_DIM),
        "{models:?}"
    );
    // A change without the CSRF token is refused; with it, it goes through.
    let body = json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 1 });
    let r = c.post(s.http("/api/admin/rooms")).header("cookie", &a.cookie).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 403);
    let r = c
        .post(s.http("/api/admin/rooms"))
        .header("cookie", &a.cookie)
        .header("x-csrf-token", "forged")
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    let r = c
        .post(s.http("/api/admin/rooms"))
        .header("cookie", &a.cookie)
        .header("x-csrf-token", &a.csrf)
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let room: Value = r.json().await.unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(1600)).await;

    // Live rooms carry a spectator token; trials replay; the export is a zip.
    let (_, r) = get(&s, "/api/admin/rooms", Some(&a.cookie)).await;
    let rooms: Vec<Value> = r.json().await.unwrap();
    let mine = rooms.iter().find(|r| r["room_id"] == room["room_id"]).unwrap();
    assert!(mine["spectator_token"].as_str().unwrap().len() == 32);
    let (_, r) = get(&s, "/api/admin/trials", Some(&a.cookie)).await;
    let trials: Vec<Value> = r.json().await.unwrap();
    let t = trials[0]["trial_id"].as_i64().unwrap();
    let (code, r) = get(&s, &format!("/api/admin/trials/{t}"), Some(&a.cookie)).await;
    assert_eq!(code, 200);
    let replay: Value = r.json().await.unwrap();
    assert_eq!(replay["ticks"].as_array().unwrap().len(), 51, "ticks 0..=50 of a 1 s trial");
    assert_eq!(replay["ticks"][0][1].as_array().unwrap().len(), 2, "two herders");
    let (code, r) = get(&s, "/api/admin/export?format=tidy", Some(&a.cookie)).await;
    assert_eq!(code, 200);
    assert_eq!(r.headers()["content-type"], "application/zip");
    let bytes = r.bytes().await.unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes.to_vec())).unwrap();
    let names: Vec<String> = (0..zip.len()).map(|i| zip.by_index(i).unwrap().name().unwrap().to_string()).collect();
    for f in [
        "herder_ticks.csv",
        "target_ticks.csv",
        "trials.csv",
        "trial_herders.csv",
        "selection.csv",
        "events.csv",
        "participants.csv",
        "participant_trials.csv",
        "codebook.md",
        "codebook.json",
    ] {
        assert!(names.contains(&f.to_string()), "{f} in {names:?}");
    }
    let (code, r) = get(&s, "/api/admin/export?format=parquet", Some(&a.cookie)).await;
    assert_eq!(code, 200);
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(r.bytes().await.unwrap().to_vec())).unwrap();
    let names: Vec<String> = (0..zip.len()).map(|i| zip.by_index(i).unwrap().name().unwrap().to_string()).collect();
    assert!(
        names.contains(&"herder_ticks.parquet".to_string()) && names.contains(&"participants.parquet".to_string()),
        "{names:?}"
    );
    let (code, _) = get(&s, "/api/admin/export?format=xml", Some(&a.cookie)).await;
    assert_eq!(code, 400);
    // No such study or room: 404, saying which.
    let (code, r) = get(&s, "/api/admin/export?format=tidy&study=999", Some(&a.cookie)).await;
    assert_eq!(code, 404);
    assert!(r.text().await.unwrap().contains("no study 999"));
    let (code, r) = get(&s, "/api/admin/export?format=tidy&room=999999", Some(&a.cookie)).await;
    assert_eq!(code, 404);
    assert!(r.text().await.unwrap().contains("no room 999999"));

    // Logout ends the session.
    let r = c.post(s.http("/api/admin/logout")).header("cookie", &a.cookie).header("x-csrf-token", &a.csrf).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let (code, _) = get(&s, "/api/admin/me", Some(&a.cookie)).await;
    assert_eq!(code, 401);

    // Five failures lock the account name for a while (even with the right password).
    for _ in 0..5 {
        let _ = login(&s, "lab", "nope").await;
    }
    let e = login(&s, "lab", "correct horse battery").await.err().unwrap();
    assert_eq!(e.0, 429, "{e:?}");

    s.shutdown().await;
    let actions: Vec<(String,)> =
        sqlx::query_as("SELECT action FROM audit_log ORDER BY id").fetch_all(&s.pool().await).await.unwrap();
    let actions: Vec<&str> = actions.iter().map(|a| a.0.as_str()).collect();
    for want in ["admin_created", "login_failed", "login", "room_opened", "export", "logout", "login_rate_limited"] {
        assert!(actions.contains(&want), "{want} not in the audit log: {actions:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn closed_rooms_and_participant_isolation() {
    let mut s = TestServer::start_with(|c| c.open_rooms = false).await;
    let r = reqwest::Client::new().post(s.http("/api/rooms")).json(&json!({ "kind": "solo" })).send().await.unwrap();
    assert_eq!(r.status(), 403);
    assert_eq!(reqwest::get(s.http("/api/rooms")).await.unwrap().status(), 403);
    // Closed rooms close the flow too: participants enter only an admin's studies.
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = c.get(s.http("/join?PROLIFIC_PID=aaa")).send().await.unwrap();
    assert_eq!(r.status(), 403, "no bare /join on a closed server");
    corral_server::cli::admin::create_user(&s.pool().await, "lab", "correct horse battery").await.unwrap();
    let admin = login(&s, "lab", "correct horse battery").await.unwrap();
    let r = c
        .post(s.http("/api/admin/studies"))
        .header("cookie", &admin.cookie)
        .header("x-csrf-token", &admin.csrf)
        .json(&json!({ "file": "human-aa.toml" }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let link = r.json::<Value>().await.unwrap()["link"].as_str().unwrap().to_string();
    // Two participants: each sees only their own record, and nothing of the other.
    let tok = |r: reqwest::Response| r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string();
    let a = tok(c.get(s.http(&format!("{link}&PROLIFIC_PID=aaa"))).send().await.unwrap());
    let b = tok(c.get(s.http(&format!("{link}&PROLIFIC_PID=bbb"))).send().await.unwrap());
    let post = |t: &str, v: Value| c.post(s.http(&format!("/api/participants/{t}"))).json(&v).send();
    post(&a, json!({ "step": "consent", "agree": true })).await.unwrap();
    post(&a, json!({ "step": "demographics", "age": 40, "gender": "male", "handedness": "left", "gaming": "never" }))
        .await
        .unwrap();
    let vb: Value = c.get(s.http(&format!("/api/participants/{b}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(vb["step"], "consent", "B is where B is");
    let text = c.get(s.http(&format!("/api/participants/{a}"))).send().await.unwrap().text().await.unwrap();
    assert!(!text.contains("\"age\"") && !text.contains("aaa"), "the flow never echoes demographics or ids: {text}");
    s.shutdown().await;
}

/// The live monitor's room actions. The room list says what each room is; a message
/// reaches every client of the room as a notice and is logged; ending a room interrupts its
/// trial (`admin_ended`) with the reason logged, and its clients see it finish. Bad bodies,
/// unknown and finished rooms are refused and change nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_admin_messages_and_ends_a_live_room_and_both_are_logged() {
    use common::{Client, ONE_PLAYER_ONE_TA, token};
    use corral_protocol::{Phase, ServerMsg};
    let mut s = TestServer::start().await;
    let a = common::admin_login(&s).await;
    let (code, room) = common::admin_post(
        &s,
        &a,
        "/api/admin/rooms",
        json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1 }),
    )
    .await;
    assert_eq!(code, 201, "{room}");
    let id = room["room_id"].as_i64().unwrap();
    let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    c.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, .. }).then_some(())).await;
    let (code, rooms) = common::admin_get(&s, &a, "/api/admin/rooms").await;
    assert_eq!(code, 200);
    let r = rooms.as_array().unwrap().iter().find(|r| r["room_id"] == id).unwrap().clone();
    assert_eq!(
        (r["purpose"].as_str(), r["study"].as_str(), r["seat_labels"].clone()),
        (Some("admin"), None, json!(["human"])),
        "{r}"
    );
    assert!(!r["conditions"].as_str().unwrap().is_empty(), "{r}");

    let at = |what: &str| format!("/api/admin/rooms/{id}/{what}");
    for (path, body) in [
        (at("message"), json!({ "text": "" })),
        (at("message"), json!({ "text": "x".repeat(281) })),
        (at("message"), json!({ "text": "two\nlines" })),
        (at("message"), json!({ "text": "hi", "html": "<b>" })),
        (at("end"), json!({ "reason": "   " })),
        (at("end"), json!({})),
    ] {
        let (code, e) = common::admin_post(&s, &a, &path, body.clone()).await;
        assert!((400..500).contains(&code) && e["error"].is_string(), "{path} {body}: {code} {e}");
    }
    let (code, _) = common::admin_post(&s, &a, "/api/admin/rooms/999999/message", json!({ "text": "hi" })).await;
    assert_eq!(code, 404);

    let (code, _) = common::admin_post(&s, &a, &at("message"), json!({ "text": "Please keep the tab open." })).await;
    assert_eq!(code, 202);
    let notice = c.until(3.0, |m| if let ServerMsg::Notice { text } = m { Some(text.clone()) } else { None }).await;
    assert_eq!(notice, "Please keep the tab open.");
    let (code, _) = common::admin_post(&s, &a, &at("end"), json!({ "reason": "participant asked to stop" })).await;
    assert_eq!(code, 202);
    let why = c
        .until(3.0, |m| match m {
            ServerMsg::PhaseChanged { phase: Phase::Finished, reason, .. } => Some(reason.clone()),
            _ => None,
        })
        .await;
    assert_eq!(why.as_deref(), Some("admin_ended"));
    // Finished: a second end is refused.
    let mut code = 0;
    for _ in 0..50 {
        code = common::admin_post(&s, &a, &at("end"), json!({ "reason": "again" })).await.0;
        if code == 409 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert_eq!(code, 409);
    s.shutdown().await;
    let pool = s.pool().await;
    let events: Vec<(String, String)> =
        sqlx::query_as("SELECT kind, data FROM events WHERE kind IN ('admin_message', 'admin_ended') ORDER BY id")
            .fetch_all(&pool)
            .await
            .unwrap();
    let events: Vec<(String, Value)> = events.into_iter().map(|(k, d)| (k, serde_json::from_str(&d).unwrap())).collect();
    assert_eq!(
        events,
        [
            ("admin_message".to_string(), json!({ "text": "Please keep the tab open." })),
            ("admin_ended".to_string(), json!({ "reason": "participant asked to stop" }))
        ]
    );
    let trial: (String, Option<String>) =
        sqlx::query_as("SELECT outcome, end_reason FROM trials WHERE room_id = ?").bind(id).fetch_one(&pool).await.unwrap();
    assert_eq!(trial, ("interrupted".to_string(), Some("admin_ended".to_string())));
    let audited: Vec<(String,)> =
        sqlx::query_as("SELECT action FROM audit_log WHERE action IN ('room_message', 'room_ended') ORDER BY id")
            .fetch_all(&pool)
            .await
            .unwrap();
    assert_eq!(audited, [("room_message".to_string(),), ("room_ended".to_string(),)]);
}
