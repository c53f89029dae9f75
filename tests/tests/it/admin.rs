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
    for path in ["/api/admin/rooms", "/api/admin/logout", "/api/admin/studies", "/api/admin/studies/1/slots"] {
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
