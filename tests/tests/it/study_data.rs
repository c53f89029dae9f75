//! Study-grade data end to end: a human-AA study with two AA conditions and four
//! participants (bots through the real flow: HTTP steps, real WebSockets, holding W) is
//! exported; every participant × trial is linked to its condition, AA policy and model
//! hash; `--room` exports only its participants; single- and two-herder exports have the
//! same columns; the Unity layout round-trips the original recordings column by column;
//! an import into the database of a running server loses nothing; a folder import with a
//! header-only file works and a re-import is a no-op.
//!
//! The study export is left in `target/test-exports/study-data/` for the Python check
//! (`python/tests/test_export.py`: the codebook's dtypes, the participant × trial table,
//! engagement from Unity's `tKrun`), which scripts/test runs after these tests.

use crate::common;

use common::{Client, TestServer, admin_login as admin, admin_post as post};
use corral_protocol::ServerMsg;
use corral_server::files::export::{ExportOptions, Format, export_with};
use corral_server::files::import::{Imported, import_file};
use serde_json::{Value, json};
use sha2::Digest;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const STUDY: &str = r#"
name = "two co-herders"
seed = 11
partner = "aa"
lobby_fallback = "aa"
consent = "Test study."
countdown_s = 0
inter_trial_s = 0.1
completion_codes = { completed = "TWO-OK", no_partner = "TWO-NP", interrupted = "TWO-INT" }

[[aa_conditions]]
name = "heuristic-sca"
policy = "sca"

[[aa_conditions]]
name = "hs-drl"
policy = "onnx:hs-drl"

[[blocks]]
name = "solo practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "6"
time_limit_s = 0.4

[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "iniExperimentC-HumanAA-HumanPlayer{player}"
trials = "7-8"
time_limit_s = 8
"#;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

async fn join(base: &str, link: &str) -> String {
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = c.get(format!("{base}{link}")).send().await.unwrap();
    assert_eq!(r.status(), 303, "{link}");
    r.headers()["location"].to_str().unwrap().trim_start_matches("/p/").to_string()
}

/// A bot in a seat: holds W, turning slowly, answers pings and, after each trial, reports
/// its attention as a browser does (never hidden, 50 frames a second), until the room closes.
async fn hold_w(mut c: Client) {
    let mut beat = tokio::time::interval(std::time::Duration::from_millis(20));
    let mut yaw: f64 = 0.0;
    loop {
        tokio::select! {
            _ = beat.tick() => {
                yaw += 0.02;
                c.seq += 1;
                let m = corral_protocol::ClientMsg::Input { seq: c.seq, keys: 1, yaw };
                if futures_util::SinkExt::send(&mut c.ws, tokio_tungstenite::tungstenite::Message::Text(m.encode().into())).await.is_err() {
                    return;
                }
            }
            m = c.next_msg() => match m {
                None => return,
                Some(ServerMsg::TrialEnd { trial_index, duration_s, .. }) => {
                    let report = corral_protocol::AttentionReport {
                        observed_s: duration_s,
                        frames: (duration_s * 50.0) as u32,
                        fps_median: 50.0,
                        fps_p5: 50.0,
                        longest_frame_ms: 20.0,
                        longest_idle_s: 0.02,
                        keyboard_layout: "qwerty".into(),
                        ..Default::default()
                    };
                    let m = corral_protocol::ClientMsg::Attention { trial_index, report };
                    if futures_util::SinkExt::send(&mut c.ws, tokio_tungstenite::tungstenite::Message::Text(m.encode().into())).await.is_err() {
                        return;
                    }
                }
                Some(_) => {}
            },
        }
    }
}

/// One participant through the flow, a bot in every room; returns the steps that had rooms.
async fn participant(base: String, ws: String, link: String, pid: String) -> Vec<String> {
    let p = join(&base, &format!("{link}&PROLIFIC_PID={pid}&STUDY_ID=prolific-study&SESSION_ID=sess-{pid}")).await;
    let http = reqwest::Client::new();
    let url = format!("{base}/api/participants/{p}");
    let mut seen = Vec::new();
    let mut bots = Vec::new();
    let mut last_token = String::new();
    for _ in 0..1200 {
        let v: Value = http.get(&url).send().await.unwrap().json().await.unwrap();
        let step = v["step"].as_str().unwrap_or("").to_string();
        let answer = match step.as_str() {
            "consent" => Some(json!({ "step": "consent", "agree": true })),
            "demographics" => {
                Some(json!({ "step": "demographics", "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" }))
            }
            "instructions" => Some(json!({ "step": "instructions" })),
            "controls" => Some(json!({ "step": "controls", "keys": ["w", "a", "s", "d"], "mouse_moved": true })),
            "debrief" => {
                let r =
                    http.post(&url).json(&json!({ "step": "debrief", "comments": format!("fun, {pid}") })).send().await.unwrap();
                assert_eq!(r.status(), 200);
                break;
            }
            _ => None,
        };
        if let Some(a) = answer {
            let r = http.post(&url).json(&a).send().await.unwrap();
            assert_eq!(r.status(), 200, "{step}: {}", r.text().await.unwrap());
            continue;
        }
        if let Some(t) = v["seat_token"].as_str()
            && t != last_token
        {
            last_token = t.to_string();
            seen.push(step.clone());
            let (c, _) = Client::join(&ws, t).await;
            bots.push(tokio::spawn(hold_w(c)));
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    for b in bots {
        b.abort();
    }
    seen
}

fn sha_of(path: &Path) -> String {
    hex::encode(sha2::Sha256::digest(std::fs::read(path).unwrap()))
}

fn csv_rows(path: &Path) -> Vec<BTreeMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let headers = r.headers().unwrap().clone();
    r.records()
        .map(|rec| headers.iter().zip(rec.unwrap().iter()).map(|(h, v)| (h.to_string(), v.to_string())).collect())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_human_aa_study_exports_every_participant_trial_with_its_condition_and_agent() {
    let mut s = TestServer::start().await;
    let a = admin(&s).await;
    let (code, st) = post(&s, &a, "/api/admin/studies", json!({ "toml": STUDY })).await;
    assert_eq!(code, 201, "{st}");
    let study = st["study_id"].as_i64().unwrap();
    let link = st["link"].as_str().unwrap().to_string();
    let mut tasks = Vec::new();
    for i in 0..4 {
        let (base, ws, link, pid) = (s.http(""), s.ws_url(), link.clone(), format!("BOT{i}"));
        tasks.push(tokio::spawn(participant(base, ws, link, pid)));
    }
    for t in tasks {
        assert_eq!(t.await.unwrap(), vec!["practice", "trials"], "a solo block, then the paired block");
    }
    s.shutdown().await;
    let pool = s.pool().await;

    // What each participant was assigned, from the database.
    let rows: Vec<(i64, String)> = sqlx::query_as("SELECT id, assignment FROM participants WHERE corral_study = ? ORDER BY id")
        .bind(study)
        .fetch_all(&pool)
        .await
        .unwrap();
    assert_eq!(rows.len(), 4);
    let names = ["heuristic-sca", "hs-drl"];
    let policies = ["sca", "onnx:hs-drl"];
    let hs_sha = sha_of(&repo().join("models/hs-drl.onnx"));
    let mut expected = Vec::new();
    let mut per_condition = [0; 2];
    for (id, assignment) in &rows {
        let a: Value = serde_json::from_str(assignment).unwrap();
        let c = a["aa_condition"].as_u64().unwrap() as usize;
        per_condition[c] += 1;
        expected.push(json!({
            "participant_id": id, "aa_condition": names[c], "policy": policies[c],
            "model_sha256": if c == 1 { json!(hs_sha) } else { Value::Null }, "trials": 3,
        }));
    }
    assert_eq!(per_condition, [2, 2], "the between-subjects conditions are balanced");

    // The export, left for the Python check.
    let fixture = repo().join("target/test-exports/study-data");
    let _ = std::fs::remove_dir_all(&fixture);
    let tidy = fixture.join("tidy");
    let o = ExportOptions { study: Some(study), format: Some(Format::Tidy), ..Default::default() };
    let r = export_with(&pool, &o, &tidy).await.unwrap();
    assert_eq!(r.trials, 12, "4 participants x (1 practice + 2 test)");
    assert_eq!(r.participants, 4);
    let u = ExportOptions { study: Some(study), format: Some(Format::Unity), ..Default::default() };
    export_with(&pool, &u, &fixture.join("unity")).await.unwrap();
    let pq = ExportOptions { study: Some(study), format: Some(Format::Parquet), ..Default::default() };
    let r = export_with(&pool, &pq, &fixture.join("parquet")).await.unwrap();
    assert!(r.files.contains(&"herder_ticks.parquet".to_string()), "{:?}", r.files);
    std::fs::write(fixture.join("expected.json"), serde_json::to_string_pretty(&json!({ "participants": expected })).unwrap())
        .unwrap();

    // A live trial's ticks carry their time: tick x the tick length (the writer stores no
    // time for them; the export derives it, and once wrote 0 for every one).
    let ticks = csv_rows(&tidy.join("herder_ticks.csv"));
    assert!(ticks.len() > 1000, "{} tick rows", ticks.len());
    for r in ticks.iter().step_by(97) {
        let (tick, time): (u64, f64) = (r["tick"].parse().unwrap(), r["time_s"].parse().unwrap());
        assert_eq!(time, tick as f64 * corral_sim::TICK_S, "tick {tick}: {r:?}");
    }
    assert!(ticks.iter().any(|r| r["tick"] != "0"), "ticks after the start state are exported");

    // Each learned AA's keep-or-switch period (its card's, not covered by the file's
    // hash) is in its herder row's parameters.
    let herders = csv_rows(&tidy.join("trial_herders.csv"));
    let learned: Vec<_> = herders.iter().filter(|r| r["policy"].starts_with("onnx:")).collect();
    assert!(!learned.is_empty());
    for r in &learned {
        let p: Value = serde_json::from_str(&r["parameters"]).unwrap();
        assert_eq!(p["decision_period_s"], 1.0, "{r:?}");
    }
    assert!(herders.iter().filter(|r| r["policy"] == "sca").all(|r| !r["parameters"].contains("decision_period_s")));

    // The participant x trial table answers "who, in which condition, with which AA".
    let pt = csv_rows(&tidy.join("participant_trials.csv"));
    assert_eq!(pt.len(), 12);
    for e in &expected {
        let id = e["participant_id"].to_string();
        let mine: Vec<_> = pt.iter().filter(|r| r["participant_id"] == id).collect();
        assert_eq!(mine.len(), 3, "{id}");
        for r in &mine {
            assert_eq!(r["aa_condition"], e["aa_condition"].as_str().unwrap());
            assert_eq!(r["study_id"], study.to_string());
            if r["block_kind"] == "test" {
                assert_eq!(r["partner_kind"], "artificial");
                assert_eq!(r["partner_policy"], e["policy"].as_str().unwrap());
                assert_eq!(r["partner_model_sha256"], e["model_sha256"].as_str().unwrap_or(""));
            } else {
                assert_eq!(r["block_kind"], "practice");
                assert_eq!(r["partner_kind"], "");
            }
        }
    }
    // Every participant trial has its attention report (the bots send one after each
    // trial, as the browser does), with the participant in the seat.
    let attention = csv_rows(&tidy.join("attention.csv"));
    let mut reported: Vec<(String, String)> =
        attention.iter().map(|r| (r["participant_id"].clone(), r["trial_id"].clone())).collect();
    let mut played: Vec<(String, String)> = pt.iter().map(|r| (r["participant_id"].clone(), r["trial_id"].clone())).collect();
    reported.sort();
    played.sort();
    assert_eq!(reported, played, "one report per participant trial");
    assert!(attention.iter().all(|r| r["flags"].is_empty() && r["keyboard_layout"] == "qwerty"), "{attention:?}");
    let people = csv_rows(&tidy.join("participants.csv"));
    assert_eq!(people.len(), 4);
    for p in &people {
        assert_eq!(p["corral_study_id"], study.to_string());
        assert_eq!(p["prolific_study_id"], "prolific-study", "Prolific's STUDY_ID in its own column");
        assert!(p["prolific_pid"].starts_with("BOT"));
        assert_eq!(p["comments"], format!("fun, {}", p["prolific_pid"]), "debrief comments are exported");
        assert_eq!(p["completion_code"], "TWO-OK");
        let answers: Value = serde_json::from_str(&p["answers"]).unwrap();
        assert_eq!(answers["gaming"], "weekly", "every answer, by question id: {answers}");
        assert_eq!((p["age"].as_str(), p["age_withheld"].as_str()), ("30", "false"), "age as a number");
        assert!(!p["ended_at"].is_empty(), "the session's end is exported");
    }
    // The seat history survives the end of the session: seats keep their participant.
    let (seated,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM seats WHERE participant_id IS NOT NULL").fetch_one(&pool).await.unwrap();
    assert_eq!(seated, 8, "4 solo rooms + 4 human-AA rooms, one human seat each");

    // --room: only the participant who sat in it.
    let (room, pid): (i64, i64) =
        sqlx::query_as("SELECT room_id, participant_id FROM seats WHERE participant_id IS NOT NULL ORDER BY room_id LIMIT 1")
            .fetch_one(&pool)
            .await
            .unwrap();
    let one = s.dir.path().join("one-room");
    export_with(&pool, &ExportOptions { rooms: vec![room], ..Default::default() }, &one).await.unwrap();
    let people = csv_rows(&one.join("participants.csv"));
    assert_eq!(people.len(), 1, "--room exports only its participants");
    assert_eq!(people[0]["participant_id"], pid.to_string());
    assert!(csv_rows(&one.join("participant_trials.csv")).iter().all(|r| r["participant_id"] == pid.to_string()));
}

/// Every CSV header of an export folder, by file.
fn headers(dir: &Path) -> BTreeMap<String, String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "csv").then(|| {
                (
                    p.file_name().unwrap().to_string_lossy().to_string(),
                    std::fs::read_to_string(&p).unwrap().lines().next().unwrap().to_string(),
                )
            })
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn single_and_two_herder_exports_have_the_same_columns_and_types() {
    let mut s = TestServer::start().await;
    let solo = s.open_room(json!({ "kind": "solo", "trials": "1", "countdown_s": 0, "time_limit_s": 0.5 })).await;
    let pair = s.open_room(json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 0.5 })).await;
    let (mut c, _) = Client::join(&s.ws_url(), &common::token(&solo, 0)).await;
    c.until(10.0, |m| matches!(m, corral_protocol::ServerMsg::TrialEnd { .. }).then_some(())).await;
    tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
    s.shutdown().await;
    let pool = s.pool().await;
    let (a, b) = (s.dir.path().join("solo"), s.dir.path().join("pair"));
    for (dir, room) in [(&a, &solo), (&b, &pair)] {
        let o = ExportOptions { rooms: vec![room["room_id"].as_i64().unwrap()], ..Default::default() };
        let r = export_with(&pool, &o, dir).await.unwrap();
        assert_eq!(r.trials, 1);
    }
    assert_eq!(headers(&a), headers(&b));
    // A boolean is true/false in every row; an empty cell only where the codebook allows one.
    let book: Value = serde_json::from_str(&std::fs::read_to_string(a.join("codebook.json")).unwrap()).unwrap();
    for dir in [&a, &b] {
        for (file, table) in book["tables"].as_object().unwrap() {
            let rows = csv_rows(&dir.join(file));
            for col in table["columns"].as_array().unwrap() {
                let (name, ty) = (col["name"].as_str().unwrap(), col["type"].as_str().unwrap());
                for r in &rows {
                    let v = &r[name];
                    if v.is_empty() {
                        assert!(ty.ends_with('?'), "{file}.{name} is {ty} but empty");
                        continue;
                    }
                    match ty.trim_end_matches('?') {
                        "int" => assert!(v.parse::<i64>().is_ok(), "{file}.{name} = {v}"),
                        "float" => assert!(v.parse::<f64>().is_ok(), "{file}.{name} = {v}"),
                        "bool" => assert!(v == "true" || v == "false", "{file}.{name} = {v}"),
                        _ => {}
                    }
                }
            }
        }
    }
}

fn reference_files() -> Vec<PathBuf> {
    let mut v = Vec::new();
    for d in ["human-aa", "human-human"] {
        for e in std::fs::read_dir(repo().join("reference-data/recordings").join(d)).unwrap() {
            v.push(e.unwrap().path());
        }
    }
    v.sort();
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_unity_export_round_trips_the_original_recordings_column_by_column() {
    let dir = tempfile::tempdir().unwrap();
    let pool = corral_server::db::store::open(&dir.path().join("ref.db")).await.unwrap();
    let mut by_trial = BTreeMap::new();
    for f in reference_files() {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        if let Imported::Trial { trial_id, .. } = import_file(&pool, &name, &std::fs::read(&f).unwrap()).await.unwrap() {
            by_trial.insert(trial_id, f);
        }
    }
    assert!(by_trial.len() >= 8);
    let out = dir.path().join("out");
    export_with(&pool, &ExportOptions { format: Some(Format::Unity), ..Default::default() }, &out).await.unwrap();
    let mut run_true = 0;
    // The log holds positions to 1 mm, velocities to 1 mm/s and headings to 0.001 rad (a
    // quaternion component to half that); the recordings print 7 digits.
    let grid = 0.5 / corral_server::db::store::TICK_SCALE + 1e-6;
    for (trial, original) in &by_trial {
        let ours = std::fs::read_dir(out.join("unity"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with(&format!("_trial{trial}.csv")))
            .unwrap_or_else(|| panic!("no file for trial {trial}"));
        let (a, b) = (csv_rows(original), csv_rows(&ours));
        let name = original.file_name().unwrap().to_string_lossy().to_string();
        assert_eq!(a.len(), b.len(), "{name}: rows");
        assert_eq!(
            std::fs::read_to_string(original).unwrap().lines().next().unwrap().trim(),
            std::fs::read_to_string(&ours).unwrap().lines().next().unwrap(),
            "{name}: header"
        );
        for (i, (ra, rb)) in a.iter().zip(&b).enumerate() {
            let num = |r: &BTreeMap<String, String>, k: &str| r[k].parse::<f64>().unwrap_or_else(|_| panic!("{name}:{i} {k}"));
            for k in ra.keys() {
                let at = format!("{name} row {i} column {k}: {} vs {}", ra[k], rb[k]);
                let is_target = k.starts_with('t') && k != "time" && k[1..].starts_with(|c: char| c.is_ascii_digit());
                let suffix =
                    k.trim_start_matches(|c: char| c.is_ascii_alphabetic()).trim_start_matches(|c: char| c.is_ascii_digit());
                match (is_target, suffix) {
                    (true, "ct") => assert_eq!(ra[k], rb[k], "{at}"),
                    (true, "run") => {
                        run_true += usize::from(rb[k] == "True");
                        if ra[k] != rb[k] {
                            // Derived from the row before: a herder within 10 m of the cow.
                            // Positions to 1 mm can move a distance across 10 m only where it
                            // was within a few millimetres of it.
                            let prev = &a[i - 1];
                            let cow = k.trim_end_matches("run");
                            let (cx, cz) = (num(prev, &format!("{cow}x")), num(prev, &format!("{cow}z")));
                            let edge = prev
                                .keys()
                                .filter(|h| h.ends_with("xq") && !h.starts_with('t'))
                                .map(|h| {
                                    let p = h.trim_end_matches("xq");
                                    let d = (num(prev, &format!("{p}x")) - cx).hypot(num(prev, &format!("{p}z")) - cz);
                                    (d - corral_server::files::export::ENGAGEMENT_RADIUS_M).abs()
                                })
                                .fold(f64::INFINITY, f64::min);
                            assert!(edge < 4.0 * grid, "{at}: the nearest herder is {edge} m from the 10 m edge");
                        }
                    }
                    // Unity's cows are rigid bodies that roll and turn as they are pushed (any
                    // rotation, up to 180 degrees): not part of the model; Corral writes the identity.
                    (true, "xq" | "yq" | "zq") => assert!(num(rb, k) == 0.0, "{at}"),
                    (true, "wq") => assert!(num(rb, k) == 1.0, "{at}"),
                    (true, "y") => assert!((num(ra, k) - num(rb, k)).abs() < 1e-5, "{at}"),
                    // Their height bobs by < 2e-6 m, vertical speed < 1e-4 m/s.
                    (true, "yv") => assert!(num(ra, k).abs() < 1e-4 && num(rb, k) == 0.0, "{at}"),
                    // A rotation and its negation are the same rotation.
                    (false, "yq" | "wq") => {
                        let (qa, qb) = (num(ra, k), num(rb, k));
                        let w = if k.ends_with("yq") { k.replace("yq", "wq") } else { k.clone() };
                        let sign = if (num(ra, &w) < 0.0) == (num(rb, &w) < 0.0) { 1.0 } else { -1.0 };
                        assert!((qa - sign * qb).abs() < grid / 2.0 + 1e-6, "{at}");
                    }
                    _ => assert!((num(ra, k) - num(rb, k)).abs() < grid, "{at}"),
                }
            }
        }
    }
    assert!(run_true > 1000, "tKrun is exercised ({run_true} True cells)");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_import_while_a_server_writes_to_the_same_file_loses_nothing() {
    let mut s = TestServer::start().await;
    let room =
        s.open_room(json!({ "kind": "aa-aa", "trials": "3,4", "countdown_s": 0, "inter_trial_s": 0.1, "time_limit_s": 3 })).await;
    // Meanwhile, every reference recording goes into the same file through its own pool.
    let side = corral_server::db::store::open(&s.db).await.unwrap();
    let mut imported = 0;
    for f in reference_files() {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        if matches!(import_file(&side, &name, &std::fs::read(&f).unwrap()).await.unwrap(), Imported::Trial { .. }) {
            imported += 1;
        }
    }
    // And a second room opened after the import took ids.
    let later = s.open_room(json!({ "kind": "aa-aa", "trials": "5", "countdown_s": 0, "time_limit_s": 1 })).await;
    tokio::time::sleep(std::time::Duration::from_secs(7)).await;
    let metrics = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    s.shutdown().await;
    let lost =
        metrics.lines().find(|l| l.starts_with("corral_writer_lost")).map(|l| l.split_whitespace().last().unwrap().to_string());
    assert_eq!(lost.as_deref().unwrap_or("0"), "0", "no write lost");
    let pool = s.pool().await;
    for r in [&room, &later] {
        let trials: Vec<(i64, String, Option<i64>, i64)> = sqlx::query_as(
            "SELECT t.id, t.outcome, t.ticks, (SELECT COALESCE(SUM(k.n_ticks), 0) FROM tick_chunks k WHERE k.trial_id = t.id) FROM trials t WHERE room_id = ?",
        )
        .bind(r["room_id"].as_i64().unwrap())
        .fetch_all(&pool)
        .await
        .unwrap();
        assert!(!trials.is_empty());
        for (id, outcome, ticks, rows) in trials {
            assert_ne!(outcome, "running", "trial {id}");
            assert_eq!(ticks.unwrap() + 1, rows, "trial {id}: every tick of the live trial is there");
        }
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM rooms WHERE purpose = 'imported'").fetch_one(&pool).await.unwrap();
    assert_eq!(n, imported);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_folder_with_a_header_only_file_imports_and_again_is_a_no_op() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("recordings");
    std::fs::create_dir_all(folder.join("nested")).unwrap();
    for (i, f) in reference_files().iter().enumerate() {
        let to =
            if i % 2 == 0 { folder.join(f.file_name().unwrap()) } else { folder.join("nested").join(f.file_name().unwrap()) };
        std::fs::copy(f, to).unwrap();
    }
    let db = dir.path().join("corral.db");
    let args = || corral_server::cli::import::ImportArgs { db: db.clone(), files: vec![folder.clone()] };
    corral_server::cli::import::run(args()).await.unwrap();
    let pool = corral_server::db::store::open(&db).await.unwrap();
    let count = |q: &'static str| {
        let pool = pool.clone();
        async move { sqlx::query_as::<_, (i64,)>(q).fetch_one(&pool).await.unwrap().0 }
    };
    let files = reference_files().len() as i64;
    assert_eq!(count("SELECT COUNT(*) FROM imports").await, files, "every file, the header-only one too");
    let trials = count("SELECT COUNT(*) FROM trials").await;
    assert_eq!(trials, files - 1, "a header-only file makes no trial");
    let ticks = count("SELECT COALESCE(SUM(n_ticks), 0) FROM tick_chunks").await;
    // Imports take their outcome and times from the data.
    let (outcome, limit, duration): (String, Option<f64>, f64) = sqlx::query_as(
        "SELECT outcome, time_limit_s, duration_s FROM trials WHERE condition_source LIKE '%session1000__trialIdentifier05%'",
    )
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(outcome, "not_contained");
    assert_eq!(limit, None, "the time limit is not known");
    assert!((duration - (157.683 - 2.763052)).abs() < 1e-6, "{duration}");
    // Again: nothing changes.
    corral_server::cli::import::run(args()).await.unwrap();
    assert_eq!(count("SELECT COUNT(*) FROM trials").await, trials);
    assert_eq!(count("SELECT COALESCE(SUM(n_ticks), 0) FROM tick_chunks").await, ticks);
    // A broken file among good ones: reported, the others still go in, nothing half-written.
    std::fs::write(
        folder.join("broken.csv"),
        "p0x,p0y,p0z,p0xq,p0yq,p0zq,p0wq,cZxpos,cZy,cZz,time\n1,1,oops,0,0,0,1,0,0.2,0,0.0\n",
    )
    .unwrap();
    let e = corral_server::cli::import::run(args()).await.unwrap_err().to_string();
    assert!(e.contains("1 of"), "{e}");
    assert_eq!(count("SELECT COUNT(*) FROM trials").await, trials);
}

/// A human-AA file as the authors' analysis scripts find it.
#[derive(Debug)]
#[allow(dead_code)]
struct AuthorsFile {
    aa: String,
    /// `HumanPlayer{player}`: 0 or 1.
    player: usize,
    session: String,
    /// The trialIdentifier.
    trial: u32,
    /// The human's first position (`p0x`, `p0z`).
    p0_start: (f64, f64),
}

/// A small reader written to the conventions of the authors' scripts (their repository's
/// `Scripts/`, exp2_human_aa; not their code): the files of
/// `RAW_EXPERIMENT_DATA/HUMAN-AA_TEAM/{AA}/HumanPlayer{0|1}/{Session}/ExperimentData/`,
/// the session being the folder above `ExperimentData` (a leaf), heuristic sessions named
/// `Session1…`, a trial's file found by `trialIdentifier{NN}` in its name, the human in
/// `p0*`, the AA in `hA0*`, the cows' `t{N}run` columns without gaps, and `time`.
fn authors_human_aa_reader(root: &Path) -> Vec<AuthorsFile> {
    let mut out = Vec::new();
    let team = root.join("RAW_EXPERIMENT_DATA").join("HUMAN-AA_TEAM");
    for aa in std::fs::read_dir(&team).unwrap().map(|e| e.unwrap().path()) {
        let aa_name = aa.file_name().unwrap().to_string_lossy().to_string();
        for player in 0..2 {
            let dir = aa.join(format!("HumanPlayer{player}"));
            let Ok(sessions) = std::fs::read_dir(&dir) else { continue };
            for session in sessions.map(|e| e.unwrap().path()) {
                let name = session.file_name().unwrap().to_string_lossy().to_string();
                assert!(name.starts_with("Session"), "{}", session.display());
                if aa_name == "Heuristic" {
                    assert!(name.starts_with("Session1"), "their scripts take heuristic sessions as Session1xxx: {name}");
                }
                let data = session.join("ExperimentData");
                let leaves: Vec<PathBuf> = std::fs::read_dir(&data).unwrap().map(|e| e.unwrap().path()).collect();
                assert!(leaves.iter().all(|p| p.is_file()), "ExperimentData is a leaf folder");
                for f in leaves {
                    let file = f.file_name().unwrap().to_string_lossy().to_string();
                    let at = file.find("trialIdentifier").expect("trialIdentifier in the name") + "trialIdentifier".len();
                    let trial: u32 = file[at..at + 2].parse().expect("a two-digit trialIdentifier");
                    let text = std::fs::read_to_string(&f).unwrap();
                    let mut lines = text.lines();
                    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
                    let col = |c: &str| header.iter().position(|h| *h == c).unwrap_or_else(|| panic!("{file}: no {c}"));
                    let runs = (0..).take_while(|n| header.contains(&format!("t{n}run").as_str())).count();
                    assert!(runs > 0 && !header.contains(&format!("t{runs}x").as_str()), "{file}: t{{N}}run without gaps");
                    let (_, _, _) = (col("hA0x"), col("hA0z"), col("time"));
                    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
                    let num = |c: &str| first[col(c)].parse::<f64>().unwrap();
                    for n in 0..runs {
                        assert!(matches!(first[col(&format!("t{n}run"))], "True" | "False"), "{file}: t{n}run is a boolean");
                    }
                    out.push(AuthorsFile {
                        aa: aa_name.clone(),
                        player,
                        session: name.clone(),
                        trial,
                        p0_start: (num("p0x"), num("p0z")),
                    });
                }
            }
        }
    }
    out
}

/// Every file below `dir`, relative to it.
fn files_below(dir: &Path) -> Vec<String> {
    fn walk(d: &Path, base: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { walk(&p, base, out) } else { out.push(p.strip_prefix(base).unwrap().to_string_lossy().to_string()) }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_original_layout_names_sessions_players_and_policies_and_unfinished_trials_are_kept_apart() {
    let mut s = TestServer::start().await;
    let short = |kind: &str, extra: Value| {
        let mut r = json!({ "kind": kind, "countdown_s": 0, "inter_trial_s": 0.1, "time_limit_s": 0.5 });
        r.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        r
    };
    let p1 = s.open_room(short("human-aa", json!({ "trials": "3" }))).await;
    let p2 = s
        .open_room(short(
            "human-aa",
            json!({ "trials": "4", "conditions": "iniExperimentC-HumanAA-HumanPlayer2", "policy": "onnx:hs-drl" }),
        ))
        .await;
    let solo = s.open_room(short("solo", json!({ "trials": "1" }))).await;
    let aa = s.open_room(short("aa-aa", json!({ "trials": "5", "policy": "onnx:sp-drl" }))).await;
    // This one is still running at shutdown: interrupted.
    let long = s.open_room(json!({ "kind": "aa-aa", "trials": "6", "countdown_s": 0, "time_limit_s": 60 })).await;
    let mut bots = Vec::new();
    for r in [&p1, &p2, &solo] {
        bots.push(tokio::spawn(hold_w(Client::join(&s.ws_url(), &common::token(r, 0)).await.0)));
    }
    tokio::time::sleep(std::time::Duration::from_secs(3)).await;
    s.shutdown().await;
    for b in bots {
        b.abort();
    }
    let pool = s.pool().await;
    let id = |r: &Value| r["room_id"].as_i64().unwrap();
    // A trial that never logged a tick (interrupted before its first).
    sqlx::query("INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, outcome, end_reason, started_at) VALUES (9999, ?, 1, 'iniExperimentC', 7, 0, 60, '[{\"herder\":0,\"kind\":\"artificial\",\"policy\":\"sca\"},{\"herder\":1,\"kind\":\"artificial\",\"policy\":\"sca\"}]', '{}', 'interrupted', 'server_shutdown', '2099-01-01T10:00:00Z')")
        .bind(id(&long))
        .execute(&pool)
        .await
        .unwrap();
    let out = s.dir.path().join("original");
    let o = ExportOptions {
        format: Some(Format::Unity),
        layout: corral_server::files::export::Layout::Original,
        ..Default::default()
    };
    let r = export_with(&pool, &o, &out).await.unwrap();
    assert_eq!(r.trials, 4, "finished trials only by default");
    let files: Vec<String> = files_below(&out).into_iter().filter(|f| f.contains("FirstPersonHerding")).collect();
    let has = |prefix: &str| files.iter().any(|f| f.starts_with(prefix));
    let (r1, r2) = (id(&p1), id(&p2));
    assert!(
        has(&format!(
            "RAW_EXPERIMENT_DATA/HUMAN-AA_TEAM/Heuristic/HumanPlayer0/Session1{r1:03}/ExperimentData/FirstPersonHerding_session{r1}__trialIdentifier03_trialOrder01_"
        )),
        "{files:?}"
    );
    assert!(
        has(&format!(
            "RAW_EXPERIMENT_DATA/HUMAN-AA_TEAM/Human-Sensitive/HumanPlayer1/Session2{r2:03}/ExperimentData/FirstPersonHerding_session{r2}__trialIdentifier04_trialOrder01_"
        )),
        "{files:?}"
    );
    assert!(
        has(&format!(
            "RAW_EXPERIMENT_DATA/SOLO/Session{}/ExperimentData/FirstPersonHerding_session{}__trialIdentifier01_trialOrder01_",
            id(&solo),
            id(&solo)
        )),
        "{files:?}"
    );
    assert!(
        has(&format!(
            "OtherResults/AA-AA_SimulationData/Model1SelfPlay/Session{}/ExperimentData/FirstPersonHerding_session{}__trialIdentifier05_trialOrder01_",
            id(&aa),
            id(&aa)
        )),
        "{files:?}"
    );
    // What the authors' scripts would read of it: each human-AA file is found, its
    // human in `p0` starts where their human-human study's player `p{K}` did for
    // `HumanPlayer{K}` (trial 3 from iniExperimentC-HumanAA-HumanPlayer1, trial 4 from
    // …-HumanPlayer2), and its columns are the ones they read.
    let read = authors_human_aa_reader(&out);
    assert_eq!(read.len(), 2, "{read:?}");
    let conditions = std::fs::read_to_string(repo().join("reference-data/conditions/iniExperimentC.csv")).unwrap();
    let header: Vec<&str> = conditions.lines().next().unwrap().split(',').collect();
    for r in &read {
        let row: Vec<f64> = conditions
            .lines()
            .find(|l| l.split(',').next() == Some(&r.trial.to_string()))
            .unwrap()
            .split(',')
            .map(|v| v.parse().unwrap_or(f64::NAN))
            .collect();
        let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        let (x, z) = (col(&format!("p{}_x", r.player + 1)), col(&format!("p{}_z", r.player + 1)));
        assert!((r.p0_start.0 - x).abs() < 1e-3 && (r.p0_start.1 - z).abs() < 1e-3, "{r:?}: p{} starts at ({x}, {z})", r.player);
    }
    assert_eq!(files.len(), 4, "{files:?}");
    // With --include-unfinished: the interrupted trials too, under their own names, each
    // with a header, the one without ticks too.
    let all = s.dir.path().join("all");
    let o = ExportOptions { include_unfinished: true, ..o };
    let r = export_with(&pool, &o, &all).await.unwrap();
    assert_eq!(r.trials, 6);
    let files: Vec<String> = files_below(&all).into_iter().filter(|f| f.contains("FirstPersonHerding")).collect();
    let unfinished: Vec<&String> = files.iter().filter(|f| f.ends_with("_interrupted.csv")).collect();
    assert_eq!(unfinished.len(), 2, "{files:?}");
    for f in &files {
        let text = std::fs::read_to_string(all.join(f)).unwrap();
        let header = text.lines().next().unwrap_or("");
        assert!(header.starts_with("p0x,") || header.starts_with("hA0x,"), "{f}: {header}");
    }
    assert!(
        unfinished.iter().any(|f| std::fs::read_to_string(all.join(f)).unwrap().lines().count() == 1),
        "the trial without ticks is a header-only file"
    );
    // Time ranges select by the trial's start, with the same rooms and participants rules.
    let later = ExportOptions { since: Some("2099-01-01T09:59:00Z".into()), include_unfinished: true, ..o.clone() };
    let r = export_with(&pool, &later, &s.dir.path().join("later")).await.unwrap();
    assert_eq!(r.trials, 1, "only the trial started in 2099");
    let earlier = ExportOptions { until: Some("2099-01-01T09:59:00Z".into()), ..o.clone() };
    let r = export_with(&pool, &earlier, &s.dir.path().join("earlier")).await.unwrap();
    assert_eq!(r.trials, 5);
    let bad = ExportOptions { since: Some("yesterday".into()), ..o };
    let e = export_with(&pool, &bad, &s.dir.path().join("bad")).await.unwrap_err().to_string();
    assert!(e.contains("--since `yesterday` is not an RFC 3339 time"), "{e}");
    assert!(!s.dir.path().join("bad").exists(), "a refused export writes nothing");
}
