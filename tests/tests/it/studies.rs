//! Studies end to end over HTTP: an admin creates a shipped design and schedules a slot;
//! arrivals get balanced, stored assignments; a slot fills; a quick study runs through
//! its solo blocks and AA-paired blocks to its own completion code.

use crate::common;

use common::{Client, TestServer, admin_login as admin, admin_post as post};
use corral_protocol::{HerderKind, ServerMsg};
use serde_json::{Value, json};

async fn join(s: &TestServer, link: &str) -> Result<String, (u16, String)> {
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = c.get(s.http(link)).send().await.unwrap();
    if r.status() != 303 {
        return Err((r.status().as_u16(), r.json::<Value>().await.unwrap()["error"].as_str().unwrap_or("").to_string()));
    }
    Ok(r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_shipped_design_a_slot_and_balanced_assignments() {
    let mut s = TestServer::start().await;
    let a = admin(&s).await;
    let (code, st) = post(&s, &a, "/api/admin/studies", json!({ "file": "human-aa.toml" })).await;
    assert_eq!(code, 201, "{st}");
    let id = st["study_id"].as_i64().unwrap();
    let (code, e) = post(&s, &a, "/api/admin/studies", json!({ "file": "nope.toml" })).await;
    assert_eq!(code, 400);
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("shipped: demo.toml, single-target.toml, multi-target.toml, human-human.toml, human-aa.toml"),
        "{e}"
    );
    let (code, slot) =
        post(&s, &a, &format!("/api/admin/studies/{id}/slots"), json!({ "duration_s": 3600, "capacity": 2 })).await;
    assert_eq!(code, 201, "{slot}");
    let link = slot["link"].as_str().unwrap();
    // Page loads take no place; a place is taken at consent.
    let p0 = join(&s, link).await.unwrap();
    let p1 = join(&s, &format!("{link}&PROLIFIC_PID=abc123&STUDY_ID=pro1&SESSION_ID=x")).await.unwrap();
    let idle = join(&s, link).await.unwrap();
    for p in [&p0, &p1] {
        let v: Value = reqwest::get(s.http(&format!("/api/participants/{p}"))).await.unwrap().json().await.unwrap();
        assert_eq!(v["step"], "consent");
        assert!(v["consent_text"].as_str().unwrap().contains("artificial partner"), "the study's own consent text");
        let r = reqwest::Client::new()
            .post(s.http(&format!("/api/participants/{p}")))
            .json(&json!({ "step": "consent", "agree": true }))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let full = join(&s, link).await.unwrap_err();
    assert_eq!(full, (403, "this session is full".into()));
    // The one who opened the link and waited finds it full at consent.
    let r = reqwest::Client::new()
        .post(s.http(&format!("/api/participants/{idle}")))
        .json(&json!({ "step": "consent", "agree": true }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    assert_eq!(r.json::<Value>().await.unwrap()["error"], "this session is full");
    // A future slot is not open yet.
    let later = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64() + 3600.0;
    let (_, slot2) =
        post(&s, &a, &format!("/api/admin/studies/{id}/slots"), json!({ "starts_at": later, "duration_s": 600, "capacity": 4 }))
            .await;
    let (code, msg) = join(&s, slot2["link"].as_str().unwrap()).await.unwrap_err();
    assert_eq!(code, 403);
    assert!(msg.contains("opens in 60 minutes"), "{msg}");
    // The study link works any time.
    let p2 = join(&s, &format!("/join?study={id}")).await.unwrap();
    let v: Value = reqwest::get(s.http(&format!("/api/participants/{p2}"))).await.unwrap().json().await.unwrap();
    assert_eq!(v["step"], "consent");
    assert!(v["consent_text"].as_str().unwrap().contains("artificial partner"), "the study's own consent text");
    let r = reqwest::Client::new()
        .post(s.http(&format!("/api/participants/{p2}")))
        .json(&json!({ "step": "consent", "agree": true }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // Assignments: computed once per arrival, stored, shown, balanced.
    let d: Value = reqwest::Client::new()
        .get(s.http(&format!("/api/admin/studies/{id}")))
        .header("cookie", &a.0)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let given = d["assignments"].as_array().unwrap();
    assert_eq!(given.len(), 3);
    let conds: Vec<i64> = given.iter().map(|g| g["assignment"]["aa_condition"].as_i64().unwrap()).collect();
    assert_eq!(conds, vec![0, 1, 2], "AA conditions rotate across sessions");
    assert_eq!(d["upcoming"][0]["session"], 3);
    assert_eq!(d["upcoming"][0]["swap"], true, "the second rotation swaps players");
    assert_eq!(d["slots"].as_array().unwrap().len(), 2);
    s.shutdown().await;
    let pool = s.pool().await;
    let rows: Vec<(i64, Option<i64>, String)> =
        sqlx::query_as("SELECT session_index, slot_id, assignment FROM participants WHERE session_index IS NOT NULL ORDER BY id")
            .fetch_all(&pool)
            .await
            .unwrap();
    assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert!(rows[0].1.is_some() && rows[2].1.is_none());
    let (unassigned,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM participants WHERE session_index IS NULL").fetch_one(&pool).await.unwrap();
    assert_eq!(unassigned, 1, "the page load that never consented burnt no assignment");
}

const QUICK: &str = r#"
name = "quick"
seed = 7
partner = "aa"
consent = "Quick test study."
countdown_s = 0
inter_trial_s = 0.1
completion_codes = { completed = "QUICK-OK", no_partner = "QUICK-NP", interrupted = "QUICK-INT" }

[[aa_conditions]]
name = "sca"
policy = "sca"

[[blocks]]
name = "practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "1-2"
time_limit_s = 0.3

[[blocks]]
name = "more practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentB"
trials = "3"
time_limit_s = 0.3

[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "iniExperimentC-HumanAA-HumanPlayer{player}"
trials = "7-8"
time_limit_s = 0.3
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_runs_its_blocks_in_the_assigned_orders() {
    let mut s = TestServer::start().await;
    let a = admin(&s).await;
    let (code, st) = post(&s, &a, "/api/admin/studies", json!({ "toml": QUICK })).await;
    assert_eq!(code, 201, "{st}");
    let (code, bad) =
        post(&s, &a, "/api/admin/studies", json!({ "toml": QUICK.replace("trials = \"7-8\"", "trials = \"7-99\"") })).await;
    assert_eq!(code, 400);
    assert!(bad["error"].as_str().unwrap().contains("has no trial 25"), "{bad}");
    let p = join(&s, st["link"].as_str().unwrap()).await.unwrap();
    let http = reqwest::Client::new();
    let url = s.http(&format!("/api/participants/{p}"));
    for step in [
        json!({ "step": "consent", "agree": true }),
        json!({ "step": "demographics", "age": 25, "gender": "other", "handedness": "ambidextrous", "gaming": "monthly" }),
        json!({ "step": "instructions" }),
        json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true }),
    ] {
        assert_eq!(http.post(&url).json(&step).send().await.unwrap().status(), 200);
    }
    // Each block is a room; the participant connects to each seat as it comes.
    let mut rooms_seen = Vec::new();
    let mut clients = Vec::new();
    let mut last_token = String::new();
    for _ in 0..400 {
        let v: Value = http.get(&url).send().await.unwrap().json().await.unwrap();
        if v["step"] == "debrief" {
            assert_eq!(v["outcome"], "completed");
            break;
        }
        if let Some(t) = v["seat_token"].as_str()
            && t != last_token
        {
            last_token = t.to_string();
            rooms_seen.push(v["step"].as_str().unwrap().to_string());
            clients.push(Client::join(&s.ws_url(), t).await.0);
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(rooms_seen, vec!["practice", "practice", "trials"], "two solo blocks, then the paired block");
    let v: Value =
        http.post(&url).json(&json!({ "step": "debrief", "comments": null })).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["completion_code"], "QUICK-OK");
    // The AA partner's policy is the participant's blinded condition: not on the socket.
    let mut paired = clients.pop().unwrap();
    let herders = paired
        .until(5.0, |m| match m {
            ServerMsg::TrialStart { herders, .. } => Some(herders.clone()),
            _ => None,
        })
        .await;
    assert!(herders.iter().any(|h| h.kind == HerderKind::Artificial), "{herders:?}");
    assert!(herders.iter().all(|h| h.policy.is_none()), "{herders:?}");
    drop(clients);
    s.shutdown().await;
    // The rooms ran the blocks' trials in the assigned orders.
    let pool = s.pool().await;
    let (assignment,): (String,) = sqlx::query_as("SELECT assignment FROM participants").fetch_one(&pool).await.unwrap();
    let a: Value = serde_json::from_str(&assignment).unwrap();
    let trials: Vec<(String, i64)> =
        sqlx::query_as("SELECT condition_source, condition_trial_id FROM trials ORDER BY id").fetch_all(&pool).await.unwrap();
    let expected: Vec<(String, i64)> = a["blocks"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| {
            let file = format!("{}.csv", b[0].as_str().unwrap());
            b[1].as_array().unwrap().iter().map(move |id| (file.clone(), id.as_i64().unwrap())).collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(trials, expected);
    let kinds: Vec<(String, Option<i64>)> =
        sqlx::query_as("SELECT kind, study_id FROM rooms ORDER BY id").fetch_all(&pool).await.unwrap();
    assert_eq!(kinds.iter().map(|k| k.0.as_str()).collect::<Vec<_>>(), vec!["solo", "solo", "human-aa"]);
    assert!(kinds.iter().all(|k| k.1 == st["study_id"].as_i64()), "every room is the study's");
    // `corral export --study` takes exactly the study's trials and participants.
    let out = s.dir.path().join("study-export");
    let r = corral_server::files::export::export(
        &pool,
        &[],
        st["study_id"].as_i64(),
        corral_server::files::export::Format::Tidy,
        &out,
    )
    .await
    .unwrap();
    assert_eq!(r.trials, 5);
    let people = std::fs::read_to_string(out.join("participants.csv")).unwrap();
    assert_eq!(people.lines().count(), 2);
    assert!(people.contains(",done,completed,QUICK-OK,"), "{people}");
    assert!(people.contains(",25,false,other,ambidextrous,monthly,"), "{people}");
    let none = corral_server::files::export::export(&pool, &[], Some(999), corral_server::files::export::Format::Tidy, &out)
        .await
        .unwrap_err();
    assert!(none.to_string().contains("no study 999"));
}

/// A human-human study of two paired blocks whose first hands a lost partner's seat to an
/// AA: the one who stayed finishes that block with it and the next block too (a human-AA
/// room marked `partner_replaced`), and ends `completed`; the one who left, `disconnected`.
const LOST: &str = r#"
name = "pairs, one lost"
seed = 11
partner = "human"
lobby_timeout_s = 30
lobby_fallback = "end"
countdown_s = 0
inter_trial_s = 0.3
completion_codes = { completed = "PL-OK", partner_lost = "PL-LOST", disconnected = "PL-GONE" }

[[blocks]]
name = "practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "1"
time_limit_s = 0.3

[[blocks]]
name = "paired practice"
kind = "practice"
mode = "paired"
conditions = "iniExperimentC"
trials = "1-2"
time_limit_s = 1.5
on_partner_lost = "sca"

[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "iniExperimentC"
trials = "7-8"
time_limit_s = 0.3
"#;

/// One participant of [`LOST`]: answers every step, connects to each seat as it comes;
/// `leaves` drops the first paired seat once its trial runs and stops for good. Returns the
/// steps whose seats it took and its last view.
async fn lost_participant(base: String, ws: String, link: String, leaves: bool) -> (Vec<String>, Value) {
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = c.get(format!("{base}{link}")).send().await.unwrap();
    let p = r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string();
    let url = format!("{base}/api/participants/{p}");
    for step in [
        json!({ "step": "consent", "agree": true }),
        json!({ "step": "demographics", "age": 25, "gender": "other", "handedness": "right", "gaming": "never" }),
        json!({ "step": "instructions" }),
        json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true }),
    ] {
        assert_eq!(c.post(&url).json(&step).send().await.unwrap().status(), 200);
    }
    let (mut seen, mut clients, mut last) = (Vec::new(), Vec::new(), String::new());
    for _ in 0..600 {
        let v: Value = c.get(&url).send().await.unwrap().json().await.unwrap();
        if v["step"] == "debrief" {
            return (seen, v);
        }
        if let Some(t) = v["seat_token"].as_str()
            && t != last
        {
            last = t.to_string();
            let step = v["step"].as_str().unwrap().to_string();
            let mut client = Client::join(&ws, t).await.0;
            if leaves && step == "trials" {
                client
                    .until(10.0, |m| {
                        matches!(m, ServerMsg::Snapshot { phase: corral_protocol::Phase::Running, .. }).then_some(())
                    })
                    .await;
                seen.push(step);
                drop(client); // the browser goes away for good, and so do they
                return (seen, v);
            }
            seen.push(step);
            clients.push(client);
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("never reached the debrief: {seen:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_aa_finishes_the_lost_partner_s_block_and_the_later_paired_blocks() {
    let mut s = TestServer::start_with(|c| c.grace_s = 0.5).await;
    let a = admin(&s).await;
    let (code, st) = post(&s, &a, "/api/admin/studies", json!({ "toml": LOST })).await;
    assert_eq!(code, 201, "{st}");
    let link = st["link"].as_str().unwrap().to_string();
    let (base, ws) = (s.http(""), s.ws_url());
    let stays = tokio::spawn(lost_participant(base.clone(), ws.clone(), link.clone(), false));
    let leaves = tokio::spawn(lost_participant(base, ws, link, true));
    let (left_seen, _) = leaves.await.unwrap();
    assert_eq!(left_seen, ["practice", "trials"]);
    let (seen, end) = stays.await.unwrap();
    assert_eq!(seen, ["practice", "trials", "trials"], "the practice, the paired block with the AA stepping in, the next block");
    assert_eq!(end["outcome"], "completed", "{end}");
    s.shutdown().await;
    let pool = s.pool().await;
    let outcomes: Vec<(Option<String>,)> =
        sqlx::query_as("SELECT outcome FROM participants ORDER BY id").fetch_all(&pool).await.unwrap();
    let mut outcomes: Vec<String> = outcomes.into_iter().map(|o| o.0.unwrap_or_default()).collect();
    outcomes.sort();
    assert_eq!(outcomes, ["completed", "disconnected"]);
    // The rooms: two practices, the pair's block, then the stayer's next block with the AA.
    let rooms: Vec<(i64, String, Option<i64>)> =
        sqlx::query_as("SELECT id, kind, block_index FROM rooms ORDER BY id").fetch_all(&pool).await.unwrap();
    let kinds: Vec<(&str, Option<i64>)> = rooms.iter().map(|r| (r.1.as_str(), r.2)).collect();
    assert_eq!(kinds, [("solo", Some(0)), ("solo", Some(0)), ("human-human", Some(1)), ("human-aa", Some(2))]);
    let out = s.dir.path().join("export");
    corral_server::files::export::export(&pool, &[], st["study_id"].as_i64(), corral_server::files::export::Format::Tidy, &out)
        .await
        .unwrap();
    let text = std::fs::read_to_string(out.join("trial_herders.csv")).unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let replaced: Vec<csv::StringRecord> =
        r.records().map(Result::unwrap).filter(|r| &r[col("partner_replaced")] == "true").collect();
    // Trial 2 of the paired practice (trial 1 was interrupted when the grace ran out) and
    // both trials of the test block.
    assert_eq!(replaced.len(), 3, "{text}");
    assert!(replaced.iter().all(|r| (&r[col("kind")], &r[col("policy")]) == ("artificial", "sca")), "{text}");
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let test_block: Vec<&str> = trials.lines().filter(|l| l.contains(",human-aa,")).collect();
    assert_eq!(test_block.len(), 2, "{trials}");
}
