//! Attention signals: a participant's page reports, after each trial, how long the tab was
//! hidden, blur, idle stretches and the frame rate (protocol 2.1 `attention`); the server
//! checks it, stores it once per trial and seat, flags it by the thresholds, exports it and
//! shows it on the admin's participants screen. `pause_when_hidden` pauses a room while a
//! participant's tab is hidden.

use crate::common::{self, Client, ONE_PLAYER_ONE_TA, TWO_PLAYER_ONE_TA, TestServer, token};
use corral_protocol::{AttentionReport, ClientMsg, ErrorCode, Phase, ServerMsg};
use serde_json::json;

fn report(hidden_s: f64) -> AttentionReport {
    AttentionReport {
        observed_s: 6.0,
        hidden_s,
        hidden_count: u32::from(hidden_s > 0.0),
        blur_s: 0.5,
        blur_count: 1,
        pointer_lock_lost: 0,
        longest_idle_s: 1.5,
        frames: 350,
        fps_median: 60.0,
        fps_p5: 48.0,
        longest_frame_ms: 35.0,
        keyboard_layout: "azerty".into(),
    }
}

/// The server's answer to an attention report: Some(error message) or None (accepted: no
/// error before the next snapshot after a round trip).
async fn answer(c: &mut Client, trial_index: u32, r: AttentionReport) -> Option<String> {
    c.send(&ClientMsg::Attention { trial_index, report: r }).await;
    // A ping-free marker: an input is answered by nothing, so wait a few snapshots.
    let mut snapshots = 0;
    c.until(3.0, |m| match m {
        ServerMsg::Error { code, message, fatal, .. } => {
            assert_eq!((*code, *fatal), (ErrorCode::Malformed, false), "{message}");
            Some(Some(message.clone()))
        }
        ServerMsg::Snapshot { .. } => {
            snapshots += 1;
            (snapshots > 10).then_some(None)
        }
        _ => None,
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn attention_reports_are_checked_stored_once_flagged_and_exported() {
    let mut s = TestServer::start().await;
    // Two 1-s trials, 3 s apart: the reports go in during the pause between them.
    let room = s
        .open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "trials": "1,1", "time_limit_s": 1.0,
                           "countdown_s": 0.1, "inter_trial_s": 3.0 }))
        .await;
    let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let e = answer(&mut c, 0, report(0.0)).await.expect("refused before any trial ended");
    assert!(e.contains("no trial has ended"), "{e}");
    c.send(&ClientMsg::Visibility { hidden: true }).await;
    c.send(&ClientMsg::Visibility { hidden: false }).await;
    c.until(5.0, |m| matches!(m, ServerMsg::TrialEnd { trial_index: 0, .. }).then_some(())).await;
    // Out of range, another trial, a spectator's report: refused, nothing stored.
    let e = answer(&mut c, 0, AttentionReport { hidden_s: 60.0, ..report(0.0) }).await.expect("over the observed time");
    assert!(e.contains("hidden_s"), "{e}");
    let e = answer(&mut c, 0, AttentionReport { keyboard_layout: "<b>".into(), ..report(0.0) }).await.expect("a bad layout");
    assert!(e.contains("keyboard_layout"), "{e}");
    let e = answer(&mut c, 3, report(0.0)).await.expect("a trial that did not just end");
    assert!(e.contains("not the trial that ended last"), "{e}");
    c.send_raw(r#"{"type":"attention","trial_index":0,"report":{"observed_s":1}}"#).await;
    let e = c.until(3.0, |m| if let ServerMsg::Error { message, .. } = m { Some(message.clone()) } else { None }).await;
    assert!(e.contains("missing field"), "{e}");
    // The report: accepted once, then refused as a repeat.
    assert_eq!(answer(&mut c, 0, report(4.2)).await, None);
    let e = answer(&mut c, 0, report(0.0)).await.expect("a second report of the same trial");
    assert!(e.contains("already reported"), "{e}");
    // The second trial's report, attentive.
    c.until(8.0, |m| matches!(m, ServerMsg::TrialEnd { trial_index: 1, .. }).then_some(())).await;
    c.send(&ClientMsg::Attention { trial_index: 1, report: report(0.0) }).await;
    c.until(3.0, |m| matches!(m, ServerMsg::PhaseChanged { phase: Phase::Finished, .. }).then_some(())).await;
    drop(c);
    s.shutdown().await;

    let pool = s.pool().await;
    let rows: Vec<(i64, f64, i64, String, String)> = sqlx::query_as(
        "SELECT t.trial_index, a.hidden_s, a.hidden_count, a.keyboard_layout, a.flags FROM trial_attention a \
         JOIN trials t ON t.id = a.trial_id ORDER BY t.trial_index",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    assert_eq!(
        rows,
        vec![(0, 4.2, 1, "azerty".into(), "hidden".into()), (1, 0.0, 0, "azerty".into(), String::new())],
        "the default thresholds flag 4.2 s hidden"
    );
    let kinds: Vec<(String,)> =
        sqlx::query_as("SELECT kind FROM events WHERE kind LIKE 'tab_%' ORDER BY id").fetch_all(&pool).await.unwrap();
    assert_eq!(kinds.iter().map(|k| k.0.as_str()).collect::<Vec<_>>(), ["tab_hidden", "tab_visible"]);

    // The export has it, in every format, described by the codebook.
    use corral_server::files::export::{Format, export};
    for (format, file) in
        [(Format::Tidy, "attention.csv"), (Format::Parquet, "attention.parquet"), (Format::Jsonl, "attention.csv")]
    {
        let out = s.dir.path().join(format!("export-{format:?}"));
        let r = export(&pool, &[], None, format, &out).await.unwrap();
        assert!(r.files.iter().any(|f| f == file), "{format:?}: {:?}", r.files);
        let md = std::fs::read_to_string(out.join("codebook.md")).unwrap();
        assert!(md.contains(&format!("## {file}")), "{format:?}: the codebook describes {file}");
        if format == Format::Tidy {
            let text = std::fs::read_to_string(out.join(file)).unwrap();
            let mut r = csv::Reader::from_reader(text.as_bytes());
            let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
            let col = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name} in {header:?}"));
            let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
            assert_eq!(rows.len(), 2, "{text}");
            assert_eq!((&rows[0][col("hidden_s")], &rows[0][col("flags")]), ("4.2", "hidden"));
            assert_eq!((&rows[1][col("flags")], &rows[1][col("participant_id")]), ("", ""), "an anonymous room's seat");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_when_hidden_pauses_while_the_tab_is_hidden_and_by_default_nothing_pauses() {
    let mut s = TestServer::start().await;
    for pause in [true, false] {
        let room = s
            .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 5,
                               "pause_when_hidden": pause }))
            .await;
        let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
        let (mut b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
        a.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, tick, .. } if *tick > 10).then_some(())).await;
        a.send(&ClientMsg::Visibility { hidden: true }).await;
        if pause {
            let waiting = b
                .until(3.0, |m| match m {
                    ServerMsg::PhaseChanged { phase: Phase::Paused, reason, waiting_for, .. } => {
                        assert_eq!(reason.as_deref(), Some("tab_hidden"));
                        Some(waiting_for.clone())
                    }
                    _ => None,
                })
                .await;
            assert_eq!(waiting, [0], "b waits for a");
            a.send(&ClientMsg::Visibility { hidden: false }).await;
            b.until(3.0, |m| {
                matches!(m, ServerMsg::PhaseChanged { phase: Phase::Running, reason: Some(r), .. } if r == "resumed")
                    .then_some(())
            })
            .await;
        } else {
            // A second later the trial still runs: ticks go on, no pause.
            let t0 = b.until(2.0, |m| if let ServerMsg::Snapshot { tick, .. } = m { Some(*tick) } else { None }).await;
            let t1 = b
                .until(3.0, |m| match m {
                    ServerMsg::PhaseChanged { phase: Phase::Paused, .. } => panic!("paused without pause_when_hidden"),
                    ServerMsg::Snapshot { phase: Phase::Running, tick, .. } if *tick > t0 + 50 => Some(*tick),
                    _ => None,
                })
                .await;
            assert!(t1 > t0 + 50);
        }
    }
    s.shutdown().await;
    let pool = s.pool().await;
    // (Both rooms pause later, when the test's clients go: those pauses are the seats'.)
    let paused: Vec<(String,)> = sqlx::query_as("SELECT data FROM events WHERE kind = 'paused' AND data LIKE '%tab_hidden%'")
        .fetch_all(&pool)
        .await
        .unwrap();
    assert_eq!(paused.len(), 1, "only the pause_when_hidden room paused for the hidden tab: {paused:?}");
    let hidden: (i64,) = sqlx::query_as("SELECT COUNT(*) FROM events WHERE kind = 'tab_hidden'").fetch_one(&pool).await.unwrap();
    assert_eq!(hidden.0, 2, "both rooms log the hidden tab");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_s_flagged_trials_show_on_the_admin_participants_screen() {
    use corral_server::core::attention::AttentionLimits;
    use corral_server::core::rooms::RoomRequest;
    use corral_server::http::participants::FlowConfig;
    let mut s = TestServer::start_with(|c| {
        let practice = RoomRequest {
            kind: "solo".into(),
            conditions_csv: Some(ONE_PLAYER_ONE_TA.into()),
            trials: Some("1".into()),
            time_limit_s: Some(1.0),
            countdown_s: Some(0.0),
            inter_trial_s: Some(2.0),
            // The study's thresholds: idle over 1 s is flagged, hidden time is not.
            attention: Some(AttentionLimits { max_idle_s: 1.0, max_hidden_s: 100.0, ..AttentionLimits::default() }),
            ..RoomRequest::default()
        };
        c.flow = FlowConfig { practice, lobby_timeout_s: 30.0, ..FlowConfig::demo() };
    })
    .await;
    let http = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = http.get(s.http("/join")).send().await.unwrap();
    let p = r.headers()["location"].to_str().unwrap().strip_prefix("/p/").unwrap().to_string();
    let post = |body: serde_json::Value| {
        let (http, url) = (http.clone(), s.http(&format!("/api/participants/{p}")));
        async move { http.post(url).json(&body).send().await.unwrap().json::<serde_json::Value>().await.unwrap() }
    };
    post(json!({ "step": "consent", "agree": true })).await;
    post(json!({ "step": "demographics", "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" })).await;
    post(json!({ "step": "instructions" })).await;
    let v = post(json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true })).await;
    let (mut c, _) = Client::join(&s.ws_url(), v["seat_token"].as_str().unwrap()).await;
    c.until(5.0, |m| matches!(m, ServerMsg::TrialEnd { trial_index: 0, .. }).then_some(())).await;
    c.send(&ClientMsg::Attention { trial_index: 0, report: report(3.0) }).await;
    tokio::time::sleep(std::time::Duration::from_millis(700)).await; // a writer batch
    let admin = common::admin_login(&s).await;
    let ps: serde_json::Value = reqwest::Client::new()
        .get(s.http("/api/admin/participants"))
        .header("cookie", &admin.0)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let a = &ps[0]["attention"];
    assert_eq!(a["trials"], 1, "{ps}");
    assert_eq!(a["flagged"], 1, "{ps}");
    assert_eq!(a["flags"], json!(["idle"]), "idle 1.5 s over the 1 s threshold; hidden 3 s under 100 s: {ps}");
    assert_eq!(a["hidden_s"], 3.0);
    drop(c);
    s.shutdown().await;
}
