//! The participant flow over HTTP: every step validated by the server, stored, resumable;
//! the lobby pairs arrivals, falls back after its timeout; distinct completion codes.

use crate::common;

use common::{ONE_PLAYER_ONE_TA, TWO_PLAYER_ONE_TA, TestServer};
use corral_protocol::{Phase, ServerMsg};
use corral_server::core::rooms::RoomRequest;
use corral_server::http::participants::FlowConfig;
use serde_json::{Value, json};

/// A flow whose rooms end fast: one practice trial and one paired trial of 0.5 s each.
fn quick_flow(fallback: &str) -> FlowConfig {
    let quick = |kind: &str, csv: &str| RoomRequest {
        kind: kind.into(),
        conditions_csv: Some(csv.into()),
        trials: Some("1".into()),
        time_limit_s: Some(0.5),
        countdown_s: Some(0.0),
        inter_trial_s: Some(0.1),
        ..RoomRequest::default()
    };
    let aa_csv = "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,ha2_x,ha2_z,ha2_ang,t1_x,t1_z\n1,t,60,1,1,1,0,19,1,-90,-40,-30,45,10,0.5\n";
    FlowConfig {
        practice: quick("solo", ONE_PLAYER_ONE_TA),
        trials: quick("human-aa", aa_csv),
        lobby_timeout_s: 1.0,
        lobby_fallback: fallback.into(),
        redirect: Some("https://app.prolific.com/submissions/complete?cc={code}".into()),
        ..FlowConfig::demo()
    }
}

struct P {
    base: String,
    token: String,
    http: reqwest::Client,
}

impl P {
    async fn join(s: &TestServer, query: &str) -> P {
        let http = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
        let r = http.get(s.http(&format!("/join{query}"))).send().await.unwrap();
        assert_eq!(r.status(), 303, "{:?}", r.text().await);
        let loc = r.headers()["location"].to_str().unwrap().to_string();
        let token = loc.strip_prefix("/p/").unwrap().to_string();
        P { base: s.http(""), token, http }
    }
    async fn get(&self) -> Value {
        self.http.get(format!("{}/api/participants/{}", self.base, self.token)).send().await.unwrap().json().await.unwrap()
    }
    async fn post(&self, body: Value) -> (u16, Value) {
        let r = self.http.post(format!("{}/api/participants/{}", self.base, self.token)).json(&body).send().await.unwrap();
        (r.status().as_u16(), r.json().await.unwrap())
    }
    async fn ok(&self, body: Value) -> Value {
        let (code, v) = self.post(body).await;
        assert_eq!(code, 200, "{v}");
        v
    }
    /// Polls until the step is `step` (the server advances rooms and the lobby).
    async fn until_step(&self, step: &str) -> Value {
        for _ in 0..200 {
            let v = self.get().await;
            if v["step"] == step {
                return v;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        panic!("never reached {step}: {}", self.get().await);
    }
    /// Answers every step up to the practice and connects to the practice room.
    async fn through_controls(&self, s: &TestServer) -> common::Client {
        self.ok(json!({ "step": "consent", "agree": true })).await;
        self.ok(json!({ "step": "demographics", "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" }))
            .await;
        self.ok(json!({ "step": "instructions" })).await;
        let v = self.ok(json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true })).await;
        assert_eq!(v["step"], "practice");
        common::Client::join(&s.ws_url(), v["seat_token"].as_str().unwrap()).await.0
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_step_is_validated_and_stored() {
    let mut s = TestServer::start_with(|c| c.flow = quick_flow("aa")).await;
    let p = P::join(&s, "?PROLIFIC_PID=5f3a9&STUDY_ID=st1&SESSION_ID=se1").await;
    assert_eq!(p.get().await["step"], "consent");
    assert!(p.get().await["consent_text"].as_str().unwrap().contains("cows"));
    // Out of order, refused, bad answers: clear errors, nothing changes.
    let (code, v) = p.post(json!({ "step": "instructions" })).await;
    assert_eq!(code, 409);
    assert!(v["error"].as_str().unwrap().contains("you are at `consent`"), "{v}");
    assert_eq!((v["code"].as_str(), v["step"].as_str()), (Some("stale_step"), Some("consent")), "{v}");
    let (code, v) = p.post(json!({ "step": "consent", "agree": true, "extra": 1 })).await;
    assert_eq!(code, 400, "{v}");
    assert_eq!(p.get().await["step"], "consent");
    p.ok(json!({ "step": "consent", "agree": true })).await;
    for bad in [
        json!({ "step": "demographics", "age": 12, "gender": "female", "handedness": "right", "gaming": "daily" }),
        json!({ "step": "demographics", "age": 30, "gender": "robot", "handedness": "right", "gaming": "daily" }),
        json!({ "step": "demographics", "age": 30, "gender": "male", "handedness": "both", "gaming": "daily" }),
        json!({ "step": "demographics", "age": 30, "gender": "male", "handedness": "left", "gaming": "hourly" }),
    ] {
        let (code, v) = p.post(bad).await;
        assert_eq!(code, 400, "{v}");
    }
    p.ok(json!({ "step": "demographics", "age": 30, "gender": "male", "handedness": "left", "gaming": "daily" })).await;
    p.ok(json!({ "step": "instructions" })).await;
    let (code, v) = p.post(json!({ "step": "controls", "keys": ["w", "s"], "mouse_moved": true })).await;
    assert_eq!(code, 400);
    assert!(v["error"].as_str().unwrap().contains("\"a\", \"d\""), "{v}");
    let v = p.ok(json!({ "step": "controls", "keys": ["W", "A", "S", "D"], "mouse_moved": true })).await;
    assert_eq!(v["step"], "practice");
    assert!(v["seat_token"].as_str().unwrap().len() == 32);
    // Coming back through Prolific finds the same record, at the same step.
    let again = P::join(&s, "?PROLIFIC_PID=5f3a9&STUDY_ID=st1&SESSION_ID=se2").await;
    assert_ne!(again.token, p.token);
    assert_eq!(again.get().await["step"], "practice");
    // Unknown tokens get nothing; bad Prolific ids are refused.
    let r = reqwest::get(s.http("/api/participants/00000000000000000000000000000000")).await.unwrap();
    assert_eq!(r.status(), 404);
    let r = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
        .get(s.http("/join?PROLIFIC_PID=a%20b"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    s.shutdown().await;
    let pool = s.pool().await;
    let (entry, pid, demo, consent): (String, String, String, Option<String>) =
        sqlx::query_as("SELECT entry, prolific_pid, demographics, consent_at FROM participants").fetch_one(&pool).await.unwrap();
    assert_eq!((entry.as_str(), pid.as_str()), ("prolific", "5f3a9"));
    assert!(demo.contains("\"handedness\":\"left\"") && consent.is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_arrivals_are_paired_and_finish_with_the_completed_code() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("end");
        f.trials.conditions_csv = Some(TWO_PLAYER_ONE_TA.into());
        f.lobby_timeout_s = 30.0;
        c.flow = f;
    })
    .await;
    let a = P::join(&s, "").await;
    let b = P::join(&s, "?PROLIFIC_PID=pb1&STUDY_ID=st&SESSION_ID=se").await;
    let _pa = a.through_controls(&s).await;
    let _pb = b.through_controls(&s).await;
    // Practice (0.5 s, nobody needs to play it) ends; both wait in the lobby, then pair.
    // (Each participant's page polls; the server advances them as they ask: practice
    // ends, both meet in the lobby and are paired at once.)
    let (va, vb) = tokio::join!(a.until_step("trials"), b.until_step("trials"));
    assert_ne!(va["seat_token"], vb["seat_token"]);
    let rooms: Vec<Value> = reqwest::get(s.http("/api/rooms")).await.unwrap().json().await.unwrap();
    assert!(rooms.iter().any(|r| r["kind"] == "human-human"), "a human-human room was opened");
    // Both seats must connect for the room to start: join them with WebSockets.
    let (_ca, _) = common::Client::join(&s.ws_url(), va["seat_token"].as_str().unwrap()).await;
    let (_cb, _) = common::Client::join(&s.ws_url(), vb["seat_token"].as_str().unwrap()).await;
    let d = a.until_step("debrief").await;
    assert_eq!(d["outcome"], "completed");
    let v = a.ok(json!({ "step": "debrief", "comments": "fun" })).await;
    assert_eq!(v["step"], "done");
    assert_eq!(v["completion_code"], "CORRAL-DONE");
    // The redirect (Prolific's completion page) is for Prolific participants: a lab-link
    // participant sees the code and stays.
    assert!(v["redirect"].is_null(), "{v}");
    assert_eq!(b.until_step("debrief").await["outcome"], "completed");
    let v = b.ok(json!({ "step": "debrief", "comments": null })).await;
    assert_eq!(v["completion_code"], "CORRAL-DONE");
    assert_eq!(v["redirect"], "https://app.prolific.com/submissions/complete?cc=CORRAL-DONE");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lone_arrival_gets_the_fallback_after_the_timeout() {
    // Fallback: an artificial partner.
    let mut s = TestServer::start_with(|c| c.flow = quick_flow("aa")).await;
    let p = P::join(&s, "").await;
    let _practice = p.through_controls(&s).await;
    p.until_step("lobby").await;
    let v = p.until_step("trials").await;
    let rooms: Vec<Value> = reqwest::get(s.http("/api/rooms")).await.unwrap().json().await.unwrap();
    let aa = rooms.iter().find(|r| r["kind"] == "human-aa").expect("fallback room with an AA");
    // Its AA's decision times would tell the participant's condition: admins only.
    let seats = aa["seats"].as_array().unwrap();
    assert!(seats.iter().any(|s| s["kind"] == "artificial"), "{aa}");
    assert!(seats.iter().all(|s| s.get("decisions").is_none_or(Value::is_null)), "{aa}");
    let id = aa["room_id"].as_i64().unwrap();
    let one: Value = reqwest::get(s.http(&format!("/api/rooms/{id}"))).await.unwrap().json().await.unwrap();
    assert!(one["seats"].as_array().unwrap().iter().all(|s| s.get("decisions").is_none_or(Value::is_null)), "{one}");
    let (_c, _) = common::Client::join(&s.ws_url(), v["seat_token"].as_str().unwrap()).await;
    assert_eq!(p.until_step("debrief").await["outcome"], "completed");
    s.shutdown().await;

    // Fallback: end, with its own code.
    let mut s = TestServer::start_with(|c| c.flow = quick_flow("end")).await;
    let p = P::join(&s, "").await;
    let _practice = p.through_controls(&s).await;
    let d = p.until_step("debrief").await;
    assert_eq!(d["outcome"], "no_partner");
    let v = p.ok(json!({ "step": "debrief", "comments": null })).await;
    assert_eq!(v["completion_code"], "CORRAL-NOPARTNER");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn i_do_not_agree_ends_with_its_own_code_and_takes_nothing() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("aa");
        f.content.codes.declined = Some("CORRAL-NOCONSENT".into());
        c.flow = f;
    })
    .await;
    let p = P::join(&s, "?PROLIFIC_PID=dec1&STUDY_ID=st&SESSION_ID=se").await;
    let v = p.ok(json!({ "step": "consent", "agree": false })).await;
    assert_eq!((v["step"].as_str(), v["outcome"].as_str()), (Some("done"), Some("declined")), "{v}");
    assert_eq!(v["completion_code"], "CORRAL-NOCONSENT");
    assert_eq!(v["redirect"], "https://app.prolific.com/submissions/complete?cc=CORRAL-NOCONSENT");
    assert!(v["ending_html"].as_str().unwrap().contains("not to take part"), "{v}");
    // Nothing more can be answered.
    let (code, v) = p.post(json!({ "step": "consent", "agree": true })).await;
    assert_eq!(code, 409, "{v}");
    s.shutdown().await;
    let pool = s.pool().await;
    let (outcome, consent, ended): (String, Option<String>, Option<String>) =
        sqlx::query_as("SELECT outcome, consent_at, ended_at FROM participants").fetch_one(&pool).await.unwrap();
    assert_eq!(outcome, "declined");
    assert!(consent.is_none() && ended.is_some());
}

/// Every answer is stored in the same write as the step it advances: a write that fails
/// is an error the participant is asked to retry, and nothing moved.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_write_is_a_try_again_and_moves_nothing() {
    let mut s = TestServer::start_with(|c| c.flow = quick_flow("aa")).await;
    let p = P::join(&s, "").await;
    p.ok(json!({ "step": "consent", "agree": true })).await;
    let pool = s.pool().await;
    sqlx::query(
        "CREATE TRIGGER refuse_answers BEFORE UPDATE OF demographics ON participants BEGIN SELECT RAISE(ABORT, 'disk full'); END",
    )
    .execute(&pool)
    .await
    .unwrap();
    let answers = json!({ "step": "demographics", "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" });
    let (code, v) = p.post(answers.clone()).await;
    assert_eq!(code, 503, "{v}");
    assert_eq!(v["code"], "try_again", "{v}");
    assert_eq!(p.get().await["step"], "demographics", "the step did not advance without its answer");
    let (demo,): (Option<String>,) = sqlx::query_as("SELECT demographics FROM participants").fetch_one(&pool).await.unwrap();
    assert!(demo.is_none());
    // The same answer again, once the database takes it.
    sqlx::query("DROP TRIGGER refuse_answers").execute(&pool).await.unwrap();
    assert_eq!(p.ok(answers).await["step"], "instructions");
    // The consent's write too: its place, assignment and step are one statement.
    let q = P::join(&s, "").await;
    sqlx::query(
        "CREATE TRIGGER refuse_consent BEFORE UPDATE OF consent_at ON participants BEGIN SELECT RAISE(ABORT, 'disk full'); END",
    )
    .execute(&pool)
    .await
    .unwrap();
    let (code, v) = q.post(json!({ "step": "consent", "agree": true })).await;
    assert_eq!((code, v["code"].as_str()), (503, Some("try_again")), "{v}");
    assert_eq!(q.get().await["step"], "consent");
    sqlx::query("DROP TRIGGER refuse_consent").execute(&pool).await.unwrap();
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_partner_lost_for_good_and_a_dropped_participant_have_their_endings() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("end");
        f.trials.conditions_csv = Some(TWO_PLAYER_ONE_TA.into());
        f.trials.time_limit_s = Some(30.0);
        f.trials.grace_s = Some(0.5);
        f.lobby_timeout_s = 30.0;
        c.flow = f;
    })
    .await;
    let a = P::join(&s, "").await;
    let b = P::join(&s, "").await;
    let _pa = a.through_controls(&s).await;
    let _pb = b.through_controls(&s).await;
    let (va, vb) = tokio::join!(a.until_step("trials"), b.until_step("trials"));
    let (mut ca, _) = common::Client::join(&s.ws_url(), va["seat_token"].as_str().unwrap()).await;
    let (cb, _) = common::Client::join(&s.ws_url(), vb["seat_token"].as_str().unwrap()).await;
    ca.until(5.0, |m| {
        matches!(m, corral_protocol::ServerMsg::PhaseChanged { phase: corral_protocol::Phase::Running, .. }).then_some(())
    })
    .await;
    drop(cb); // b's browser goes away and does not come back within the grace window
    // The room ends and closes a's socket too; only then does a's page ask (as a browser
    // does, a moment after the end): the ending is what it was when the room ended.
    ca.until(5.0, |m| {
        matches!(m, corral_protocol::ServerMsg::PhaseChanged { phase: corral_protocol::Phase::Finished, .. }).then_some(())
    })
    .await;
    tokio::time::sleep(std::time::Duration::from_millis(800)).await;
    let d = a.until_step("debrief").await;
    assert_eq!(d["outcome"], "partner_lost", "{d}");
    assert!(d["ending_html"].as_str().unwrap().contains("partner lost their connection"), "{d}");
    let v = a.ok(json!({ "step": "debrief", "comments": null })).await;
    assert_eq!(v["completion_code"], "CORRAL-INTERRUPTED", "partner_lost has interrupted's code unless it has its own");
    // b's ending is recorded although b never came back to ask.
    let pool = s.pool().await;
    let (outcome,): (Option<String>,) =
        sqlx::query_as("SELECT outcome FROM participants WHERE id = (SELECT MAX(id) FROM participants)")
            .fetch_one(&pool)
            .await
            .unwrap();
    assert_eq!(outcome.as_deref(), Some("disconnected"));
    let d = b.until_step("debrief").await;
    assert_eq!(d["outcome"], "disconnected", "{d}");
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_restart_ends_the_session_as_interrupted() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("aa");
        f.practice.time_limit_s = Some(60.0);
        c.flow = f;
    })
    .await;
    let p = P::join(&s, "").await;
    let _practice = p.through_controls(&s).await;
    s.shutdown().await;
    let db = s.db.clone();
    let mut again = TestServer::start_with(|c| {
        c.flow = quick_flow("aa");
        c.db = db;
    })
    .await;
    let p = P { base: again.http(""), token: p.token.clone(), http: p.http.clone() };
    let d = p.until_step("debrief").await;
    assert_eq!(d["outcome"], "interrupted", "{d}");
    assert!(d["ending_html"].as_str().unwrap().contains("problem on our side"), "{d}");
    assert_eq!(p.ok(json!({ "step": "debrief", "comments": null })).await["completion_code"], "CORRAL-INTERRUPTED");
    again.shutdown().await;
}

/// One record per participant: the same browser opening the link again (a second click,
/// the back button) comes back to it, as the same Prolific ids do.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn opening_the_link_again_resumes_the_same_record() {
    let mut s = TestServer::start_with(|c| c.flow = quick_flow("aa")).await;
    let http = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = http.get(s.http("/join")).send().await.unwrap();
    let cookie = r.headers()["set-cookie"].to_str().unwrap().split(';').next().unwrap().to_string();
    let first = r.headers()["location"].to_str().unwrap().to_string();
    let p = P { base: s.http(""), token: first.trim_start_matches("/p/").into(), http: http.clone() };
    p.ok(json!({ "step": "consent", "agree": true })).await;
    for _ in 0..2 {
        let r = http.get(s.http("/join")).header("cookie", &cookie).send().await.unwrap();
        assert_eq!(r.headers()["location"].to_str().unwrap(), first, "the same record");
    }
    s.shutdown().await;
    let pool = s.pool().await;
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM participants").fetch_one(&pool).await.unwrap();
    assert_eq!(n, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_carry_their_texts_and_questions() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("aa");
        f.content.contact = Some("Dr Herd, herd@lab.example".into());
        let one = |s: &str| Some(corral_server::core::content::Localized::One(s.into()));
        f.content.consent_details = corral_server::core::content::ConsentDetails {
            title: one("How people herd"),
            lab: one("Herding Lab, Univ. Example"),
            ethics: one("HREC 2026/123"),
        };
        f.content.questions = vec![corral_server::core::content::Question {
            id: "sleep".into(),
            kind: "number".into(),
            label: corral_server::core::content::Localized::One("Hours slept last night".into()),
            help: None,
            options: vec![],
            min: Some(0.0),
            max: Some(24.0),
            integer: false,
            max_length: None,
            required: false,
            prefer_not_to_say: true,
        }];
        c.flow = f;
    })
    .await;
    let p = P::join(&s, "").await;
    let v = p.get().await;
    assert!(v["html"].as_str().unwrap().contains("<strong>What you will do.</strong>"), "{v}");
    assert!(v["contact"].as_str().unwrap().contains("herd@lab.example"), "{v}");
    assert_eq!(v["steps"][1], "demographics");
    // The consent page lists the study's facts, the contact last; no other page does.
    let facts: Vec<(&str, &str)> = v["consent_facts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| (f["label"].as_str().unwrap(), f["value"].as_str().unwrap()))
        .collect();
    assert_eq!(
        facts,
        [
            ("Study", "How people herd"),
            ("Researchers", "Herding Lab, Univ. Example"),
            ("Ethics approval", "HREC 2026/123"),
            ("Contact", "Dr Herd, herd@lab.example")
        ]
    );
    assert!(v["trials_plan"].is_null());
    p.ok(json!({ "step": "consent", "agree": true })).await;
    let v = p.get().await;
    let ids: Vec<&str> = v["questions"].as_array().unwrap().iter().map(|q| q["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["age", "gender", "handedness", "gaming", "sleep"]);
    let base = json!({ "step": "demographics", "age": "prefer not to say", "gender": "prefer not to say", "handedness": "left", "gaming": "never" });
    let mut bad = base.clone();
    bad["sleep"] = json!(30);
    let (code, e) = p.post(bad).await;
    assert_eq!(code, 400, "{e}");
    let mut good = base.clone();
    good["sleep"] = json!(7.5);
    let v = p.ok(good).await;
    assert_eq!(v["step"], "instructions");
    // The instructions say how many trials come and how long each may take (one practice
    // and one paired trial of 0.5 s), and picture a partner.
    assert_eq!(v["consent_facts"], json!([]));
    let plan = &v["trials_plan"];
    assert_eq!(
        (plan["trials"].as_u64(), plan["longest_s"].as_f64(), plan["paired"].as_bool()),
        (Some(2), Some(0.5), Some(true)),
        "{v}"
    );
    assert_eq!(plan["field"]["cz_radius"], 4.0);
    assert!(v["strings"]["instructions_plan"].as_str().unwrap().contains("{trials}"));
    s.shutdown().await;
    let pool = s.pool().await;
    let (demo,): (String,) = sqlx::query_as("SELECT demographics FROM participants").fetch_one(&pool).await.unwrap();
    let d: Value = serde_json::from_str(&demo).unwrap();
    assert_eq!(
        d,
        json!({ "age": "prefer not to say", "gender": "prefer not to say", "handedness": "left", "gaming": "never", "sleep": 7.5 })
    );
}

const PILOT: &str = r###"
name = "pilot"
seed = 3
partner = "aa"
contact = "Dr Herd, herd@lab.example"
redirect = "https://app.prolific.com/submissions/complete?cc={code}"
completion_codes = { completed = "P-OK", declined = "P-NO" }

[texts]
consent = "## Pilot\n\nWe pilot a **game**. <img src=x onerror=alert(1)>"

[[questions]]
id = "sleep"
type = "choice"
label = "Sleep?"
options = ["badly", "well"]

[[aa_conditions]]
name = "sca"
policy = "sca"

[[blocks]]
name = "practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "1"
time_limit_s = 0.3

[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "iniExperimentC-HumanAA-HumanPlayer{player}"
trials = "7"
time_limit_s = 0.3
"###;

/// The admin previews every page; the participants table says each one's ending, code,
/// room and condition; a refused link is a page for a browser and JSON for a script.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_admin_previews_pages_and_sees_endings_and_refusals_are_pages() {
    let mut s = TestServer::start().await;
    let a = common::admin_login(&s).await;
    let (code, st) = common::admin_post(&s, &a, "/api/admin/studies", json!({ "toml": PILOT })).await;
    assert_eq!(code, 201, "{st}");
    let id = st["study_id"].as_i64().unwrap();
    let get = |path: String| {
        let cookie = a.0.clone();
        let url = s.http(&path);
        async move { reqwest::Client::new().get(url).header("cookie", cookie).send().await.unwrap().json::<Value>().await.unwrap() }
    };
    let pages = get(format!("/api/admin/studies/{id}/preview")).await;
    let names: Vec<&str> = pages.as_array().unwrap().iter().map(|p| p["page"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "consent",
            "demographics",
            "instructions",
            "controls",
            "break",
            "lobby",
            "debrief (completed)",
            "debrief (disconnected)",
            "debrief (interrupted)",
            "done (completed)",
            "done (declined)"
        ]
    );
    let consent = pages[0]["view"]["html"].as_str().unwrap();
    assert!(consent.contains("<h2>Pilot</h2>") && consent.contains("<strong>game</strong>"), "{consent}");
    assert!(!consent.contains("<img") && consent.contains("&lt;img"), "raw HTML shown as text: {consent}");
    assert_eq!(pages[1]["view"]["questions"][4]["id"], "sleep");
    assert_eq!(pages[10]["view"]["completion_code"], "P-NO");
    // Two participants: one declines, one (from Prolific) consents.
    let no = P::join(&s, &format!("?study={id}")).await;
    no.ok(json!({ "step": "consent", "agree": false })).await;
    let yes = P::join(&s, &format!("?study={id}&PROLIFIC_PID=pp1&STUDY_ID=x&SESSION_ID=y")).await;
    yes.ok(json!({ "step": "consent", "agree": true })).await;
    let v = no.get().await;
    assert!(v["redirect"].is_null(), "a lab-link participant stays on the page: {v}");
    let ps = get("/api/admin/participants".into()).await;
    let by = |pid: Option<&str>| ps.as_array().unwrap().iter().find(|p| p["prolific_pid"].as_str() == pid).unwrap().clone();
    let declined = by(None);
    assert_eq!(
        (declined["outcome"].as_str(), declined["completion_code"].as_str()),
        (Some("declined"), Some("P-NO")),
        "{declined}"
    );
    assert!(declined["condition"].is_null() && declined["ended_at"].is_string(), "{declined}");
    let consented = by(Some("pp1"));
    assert_eq!(consented["condition"], json!({ "session": 0, "aa_condition": "sca", "swap": false }), "{consented}");
    // Refusals: a page for a browser (with the study's contact), JSON for a script.
    let http = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let (_, slot) =
        common::admin_post(&s, &a, &format!("/api/admin/studies/{id}/slots"), json!({ "duration_s": 600, "capacity": 1 })).await;
    let link = slot["link"].as_str().unwrap().to_string();
    let first = P::join(&s, &link.replace("/join", "")).await;
    first.ok(json!({ "step": "consent", "agree": true })).await;
    let r = http.get(s.http(&link)).header("accept", "text/html,application/xhtml+xml").send().await.unwrap();
    assert_eq!(r.status(), 403);
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/html"));
    let page = r.text().await.unwrap();
    assert!(page.contains("This session is full") && page.contains("herd@lab.example") && !page.contains("{\""), "{page}");
    let r = http.get(s.http(&link)).send().await.unwrap();
    assert_eq!(r.status(), 403);
    assert_eq!(r.json::<Value>().await.unwrap(), json!({ "error": "this session is full", "code": "slot_full" }));
    let r = http.get(s.http("/join?slot=nope")).header("accept", "text/html").send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert!(r.text().await.unwrap().contains("This link does not work"));
    // A study link cut short in the middle of its number.
    let r = http.get(s.http(&format!("/join?study={id}x"))).header("accept", "text/html").send().await.unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains("This link does not work"));
    let r = http.get(s.http(&format!("/join?study={id}x"))).send().await.unwrap();
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "broken_link");
    s.shutdown().await;
}

/// A participant who plays longer than `--participant-timeout` keeps their place in a
/// capacity-1 slot while they are present (their seat's WebSocket traffic and the open
/// room count, not only HTTP calls, which the web client makes none of during a block);
/// a newcomer is refused all along.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_place_is_held_while_its_participant_plays() {
    let mut s = TestServer::start_with(|c| c.limits.participant_timeout_s = 2.0).await;
    let a = common::admin_login(&s).await;
    let (_, st) = common::admin_post(&s, &a, "/api/admin/studies", json!({ "file": "demo.toml" })).await;
    let id = st["study_id"].as_i64().unwrap();
    let (_, slot) =
        common::admin_post(&s, &a, &format!("/api/admin/studies/{id}/slots"), json!({ "duration_s": 600, "capacity": 1 })).await;
    let link = slot["link"].as_str().unwrap().to_string();
    let first = P::join(&s, &link.replace("/join", "")).await;
    let mut c = first.through_controls(&s).await;
    let http = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    // 6 s of play (three times the timeout), inputs flowing; a newcomer tries every second.
    let started = std::time::Instant::now();
    let mut tried = 0;
    while started.elapsed() < std::time::Duration::from_secs(6) {
        c.input(1, 0.0).await;
        let _ = tokio::time::timeout(std::time::Duration::from_millis(20), c.next_msg()).await;
        if started.elapsed().as_secs() > tried {
            tried += 1;
            let r = http.get(s.http(&link)).send().await.unwrap();
            assert_eq!(r.status(), 403, "at {:.1} s of play a newcomer got in", started.elapsed().as_secs_f64());
            assert_eq!(r.json::<Value>().await.unwrap()["code"], "slot_full");
        }
    }
    assert!(tried >= 5);
    assert_eq!(first.get().await["step"], "practice", "still playing the practice block");
    s.shutdown().await;
}

/// `on_partner_lost = "sca"`: one participant of a pair closes the browser for good; after
/// the grace window an SCA herder takes their seat, the other is told so and finishes
/// every trial with it, the export says which trials it stood in for, and the session
/// ends `completed` for the one who stayed, `disconnected` for the one who left.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_aa_takes_a_lost_partner_s_seat_and_the_other_finishes_every_trial() {
    let mut s = TestServer::start_with(|c| {
        let mut f = quick_flow("end");
        f.trials.conditions_csv = Some(TWO_PLAYER_ONE_TA.into());
        f.trials.trials = Some("1,2,1".into());
        f.trials.time_limit_s = Some(4.0);
        f.trials.grace_s = Some(0.5);
        f.trials.on_partner_lost = Some("sca".into());
        f.lobby_timeout_s = 30.0;
        c.flow = f;
    })
    .await;
    let a = P::join(&s, "").await;
    let b = P::join(&s, "").await;
    let _pa = a.through_controls(&s).await;
    let _pb = b.through_controls(&s).await;
    let (va, vb) = tokio::join!(a.until_step("trials"), b.until_step("trials"));
    let (mut ca, _) = common::Client::join(&s.ws_url(), va["seat_token"].as_str().unwrap()).await;
    let (cb, _) = common::Client::join(&s.ws_url(), vb["seat_token"].as_str().unwrap()).await;
    ca.until(5.0, |m| matches!(m, ServerMsg::PhaseChanged { phase: Phase::Running, .. }).then_some(())).await;
    drop(cb); // b's browser goes away for good
    ca.until(5.0, |m| matches!(m, ServerMsg::PhaseChanged { reason: Some(r), .. } if r == "partner_replaced").then_some(()))
        .await;
    // The next trials start with an AA in b's seat, and a herds with it to the end (a
    // holds W: the cow may be contained or time out; either way each trial ends).
    let mut starts = 0;
    loop {
        let m = ca.next_msg().await.expect("a's connection lives until the room is done");
        match m {
            ServerMsg::TrialStart { herders, .. } => {
                assert_eq!(herders.iter().filter(|h| h.kind == corral_protocol::HerderKind::Artificial).count(), 1);
                starts += 1;
            }
            ServerMsg::Snapshot { phase: Phase::Running, .. } if starts > 0 => {}
            ServerMsg::PhaseChanged { phase: Phase::Finished, reason, .. } => {
                assert_eq!(reason.as_deref(), Some("all_trials_done"));
                break;
            }
            _ => {}
        }
    }
    assert_eq!(starts, 2, "trials 2 and 3 ran with the AA");
    tokio::time::sleep(std::time::Duration::from_millis(800)).await;
    let d = a.until_step("debrief").await;
    assert_eq!(d["outcome"], "completed", "{d}");
    let d = b.until_step("debrief").await;
    assert_eq!(d["outcome"], "disconnected", "{d}");
    s.shutdown().await;
    // The export: the first trial interrupted, the next two with the AA marked.
    let pool = s.pool().await;
    let out = s.dir.path().join("export");
    corral_server::files::export::export(&pool, &[], None, corral_server::files::export::Format::Tidy, &out).await.unwrap();
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let paired: Vec<&str> = trials.lines().filter(|l| l.contains(",human-human,")).collect();
    assert_eq!(paired.len(), 3, "{trials}");
    assert!(paired[0].contains(",interrupted,partner_lost,"), "{}", paired[0]);
    let herders = std::fs::read_to_string(out.join("trial_herders.csv")).unwrap();
    let mut r = csv::Reader::from_reader(herders.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    let replaced: Vec<&csv::StringRecord> = rows.iter().filter(|r| &r[col("partner_replaced")] == "true").collect();
    assert_eq!(replaced.len(), 2, "{herders}");
    for r in &replaced {
        assert_eq!((&r[col("kind")], &r[col("policy")]), ("artificial", "sca"), "{r:?}");
    }
    let events: (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM events WHERE kind = 'partner_replaced'").fetch_one(&pool).await.unwrap();
    assert_eq!(events.0, 1);
}
