//! The participant flow over HTTP: every step validated by the server, stored, resumable;
//! the lobby pairs arrivals, falls back after its timeout; distinct completion codes.

mod common;

use common::{ONE_PLAYER_ONE_TA, TWO_PLAYER_ONE_TA, TestServer};
use corral_server::api::RoomRequest;
use corral_server::participants::FlowConfig;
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
    let (code, _) = p.post(json!({ "step": "consent", "agree": false })).await;
    assert_eq!(code, 400);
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
    let b = P::join(&s, "").await;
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
    assert_eq!(v["redirect"], "https://app.prolific.com/submissions/complete?cc=CORRAL-DONE");
    assert_eq!(b.until_step("debrief").await["outcome"], "completed");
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
    assert!(rooms.iter().any(|r| r["kind"] == "human-aa"), "fallback room with an AA");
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
