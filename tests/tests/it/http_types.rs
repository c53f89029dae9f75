//! The HTTP API's JSON is exactly the `corral_protocol::http` types the web client's
//! TypeScript is generated from: every answer the browser reads (the participant's view and
//! refusals, room health, the admin's lists, the replay) is read as its type and written
//! back to the very same JSON — nothing the type lacks, nothing it does not say.

use crate::common;

use common::{TestServer, admin_login, admin_post};
use corral_protocol::http::{
    AdminMe, AdminRoom, ApiError, AuditEntry, FlowView, ModelView, OpenedRoom, ParticipantRow, PreviewPage, QuestionKind,
    RefusalCode, ReplayHerder, ReplayTarget, RoomDetail, SlotCreated, StudyCreated, StudyDetail, StudySummary, TrialReplay,
    TrialSummary,
};
use serde_json::{Value, json};

/// Reads `text` as `$t`, checks that writing it back gives the same JSON, and returns it.
macro_rules! exactly {
    ($t:ty, $what:expr, $text:expr) => {{
        let text: &str = &$text;
        let typed: $t = serde_json::from_str(text).unwrap_or_else(|e| panic!("{}: not a {}: {e}\n{text}", $what, stringify!($t)));
        let wire: Value = serde_json::from_str(text).unwrap();
        assert_eq!(serde_json::to_value(&typed).unwrap(), wire, "{}: {} drops or adds fields", $what, stringify!($t));
        typed
    }};
}

async fn get(s: &TestServer, cookie: Option<&str>, path: &str) -> (u16, String) {
    let mut r = reqwest::Client::new().get(s.http(path));
    if let Some(c) = cookie {
        r = r.header("cookie", c);
    }
    let r = r.send().await.unwrap();
    (r.status().as_u16(), r.text().await.unwrap())
}

async fn post(s: &TestServer, path: &str, body: Value) -> (u16, String) {
    let r = reqwest::Client::new().post(s.http(path)).json(&body).send().await.unwrap();
    (r.status().as_u16(), r.text().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_the_web_client_reads_is_its_generated_type() {
    let mut s = TestServer::start().await;
    let a = admin_login(&s).await;

    // A study, a slot, a participant through it.
    let (code, st) = admin_post(&s, &a, "/api/admin/studies", json!({ "file": "human-aa.toml" })).await;
    assert_eq!(code, 201);
    let study: StudyCreated = exactly!(StudyCreated, "study created", st.to_string());
    let (code, sl) =
        admin_post(&s, &a, &format!("/api/admin/studies/{}/slots", study.study_id), json!({ "duration_s": 600, "capacity": 2 }))
            .await;
    assert_eq!(code, 201);
    let slot: SlotCreated = exactly!(SlotCreated, "slot created", sl.to_string());
    let r = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
        .get(s.http(&format!("{}&PROLIFIC_PID=typed1&STUDY_ID=s&SESSION_ID=x", slot.link)))
        .send()
        .await
        .unwrap();
    let p = r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string();
    let me = format!("/api/participants/{p}");

    // The participant's pages.
    let (code, v) = get(&s, None, &me).await;
    assert_eq!(code, 200);
    let v = exactly!(FlowView, "consent page", v);
    assert_eq!((v.step.as_str(), v.steps.first().map(String::as_str)), ("consent", Some("consent")));
    let (code, v) = post(&s, &me, json!({ "step": "consent", "agree": true })).await;
    assert_eq!(code, 200);
    let v = exactly!(FlowView, "questionnaire page", v);
    let questions = v.questions.expect("the questionnaire's step has its questions");
    assert!(questions.iter().any(|q| q.id == "age" && q.kind == QuestionKind::Number), "{questions:?}");
    // Refusals: a bad answer, an answer for another step.
    let (code, e) = post(&s, &me, json!({ "step": "demographics", "age": "old" })).await;
    assert_eq!(code, 400);
    assert_eq!(exactly!(ApiError, "bad answer", e).code, Some(RefusalCode::BadAnswer));
    let (code, e) = post(&s, &me, json!({ "step": "instructions" })).await;
    assert_eq!(code, 409);
    let e = exactly!(ApiError, "stale step", e);
    assert_eq!((e.code, e.step.as_deref()), (Some(RefusalCode::StaleStep), Some("demographics")));
    let (code, e) = get(&s, None, "/api/participants/00000000000000000000000000000000").await;
    assert_eq!(code, 404);
    assert_eq!(exactly!(ApiError, "unknown link", e).code, Some(RefusalCode::UnknownLink));

    // A short AA+AA room to have a trial to replay.
    let (code, opened) = admin_post(
        &s,
        &a,
        "/api/admin/rooms",
        json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 1, "inter_trial_s": 0 }),
    )
    .await;
    assert_eq!(code, 201, "{opened}");
    let room = exactly!(OpenedRoom, "room opened", opened.to_string());
    let cookie = Some(a.0.as_str());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let trial = loop {
        let (_, t) = get(&s, cookie, "/api/admin/trials").await;
        let trials = exactly!(Vec<TrialSummary>, "trials", t);
        if let Some(t) = trials.into_iter().find(|t| t.room_id == room.room_id && t.outcome != "running") {
            break t;
        }
        assert!(std::time::Instant::now() < deadline, "the room's trial never finished");
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    };
    assert_eq!(trial.herders, ["artificial", "artificial"]);

    // The replay: its field is the sim's, its rows the logged ones, typed.
    let (code, t) = get(&s, cookie, &format!("/api/admin/trials/{}", trial.trial_id)).await;
    assert_eq!(code, 200);
    let replay = exactly!(TrialReplay, "replay", t);
    let field = corral_sim::WorldParams::default();
    assert_eq!(
        (replay.field.half_width, replay.field.half_depth, replay.field.cz_radius, replay.dt),
        (field.half_width, field.half_depth, field.cz_radius, field.dt)
    );
    assert!(replay.ticks.len() > 10, "{} ticks", replay.ticks.len());
    let (herders, targets): (&Vec<ReplayHerder>, &Vec<ReplayTarget>) = (&replay.ticks[0].1, &replay.ticks[0].2);
    assert_eq!((herders.len(), targets.is_empty()), (2, false));
    let (code, e) = get(&s, cookie, "/api/admin/trials/999999").await;
    assert_eq!(code, 404);
    exactly!(ApiError, "no such trial", e);

    // Rooms: the admin's monitor and the open API's detail.
    let (_, r) = get(&s, cookie, "/api/admin/rooms").await;
    let rooms = exactly!(Vec<AdminRoom>, "admin rooms", r);
    assert!(rooms.iter().any(|r| r.health.room_id == room.room_id && r.spectator_token == room.spectator_token));
    let (code, r) = get(&s, None, &format!("/api/rooms/{}", room.room_id)).await;
    assert_eq!(code, 200);
    let detail = exactly!(RoomDetail, "room detail", r);
    assert!(detail.logged.iter().any(|l| l.trial_id == trial.trial_id && l.tick_rows > 0));

    // The admin's lists.
    let (_, m) = get(&s, cookie, "/api/admin/me").await;
    assert_eq!(exactly!(AdminMe, "me", m).csrf, a.1);
    // The disk as the admin page shows it (and /metrics, the same samples).
    let (code, d) = get(&s, cookie, "/api/admin/status").await;
    assert_eq!(code, 200, "{d}");
    let d = exactly!(corral_protocol::http::ServerStatus, "status", d);
    assert!(d.db_bytes > 0 && d.disk_free_bytes.is_some_and(|f| f > 0), "{d:?}");
    assert_eq!((d.min_free_disk_bytes, d.disk_low), (1 << 30, d.disk_free_bytes.unwrap() < 1 << 30));
    let metrics = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    for m in ["corral_db_bytes", "corral_disk_free_bytes", "corral_db_growth_bytes_per_hour", "corral_disk_low"] {
        assert!(metrics.contains(m), "{m} in /metrics");
    }
    let (code, _) = get(&s, None, "/api/admin/status").await;
    assert_eq!(code, 401, "the status is the admin's");
    let (_, st) = get(&s, cookie, "/api/admin/studies").await;
    assert!(exactly!(Vec<StudySummary>, "studies", st).iter().any(|x| x.study_id == study.study_id && x.participants == 1));
    let (_, d) = get(&s, cookie, &format!("/api/admin/studies/{}", study.study_id)).await;
    let d = exactly!(StudyDetail, "study", d);
    let names: Vec<&str> = d.aa_conditions.iter().map(|c| c.name.as_str()).collect();
    let design: Vec<&str> = d.design["aa_conditions"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, design, "the typed AA conditions are the design's");
    assert_eq!(d.assignments.len(), 1);
    assert!(d.assignments[0].assignment.is_some());
    let (_, pv) = get(&s, cookie, &format!("/api/admin/studies/{}/preview", study.study_id)).await;
    let pages = exactly!(Vec<PreviewPage>, "preview", pv);
    assert_eq!(pages[0].page, "consent");
    let (_, ps) = get(&s, cookie, "/api/admin/participants").await;
    let ps = exactly!(Vec<ParticipantRow>, "participants", ps);
    let row = ps.iter().find(|r| r.prolific_pid.as_deref() == Some("typed1")).expect("the participant is listed");
    assert!(row.condition.is_some() && row.consent_at.is_some(), "{row:?}");
    let (_, ms) = get(&s, cookie, "/api/admin/models").await;
    let models = exactly!(Vec<ModelView>, "models", ms);
    assert_eq!(models.len(), 2);
    for m in &models {
        // The summary is what the card says.
        assert_eq!(m.summary.training_mode.as_deref(), m.card["training"]["mode"].as_str(), "{}", m.policy);
        let sca = m.summary.partner_sca.as_ref().expect("the shipped cards are evaluated beside SCA");
        assert_eq!(sca.success_rate, m.card["evaluation"]["partner_sca"]["success_rate"].as_f64(), "{}", m.policy);
        assert_eq!(m.sha256, m.card["sha256"].as_str().unwrap());
        // The period the card names (the shipped HS-DRL checks every 1 s, SP-DRL every 2 s).
        let period = m.card["observation"]["decision_period_s"].as_f64().unwrap_or(2.0);
        assert_eq!(m.decision_period_s, Some(period), "{}", m.policy);
        assert_eq!(period, if m.policy == "onnx:hs-drl" { 1.0 } else { 2.0 });
    }
    let (_, au) = get(&s, cookie, "/api/admin/audit").await;
    assert!(exactly!(Vec<AuditEntry>, "audit", au).iter().any(|e| e.action == "study_created"));
    s.shutdown().await;
}
