//! Export and import: every format from a real server's log; the Unity layout matches the
//! reference recordings and imports back to the same ticks; the references import.

use crate::common;
use corral_server::db::store::{HerderRow, TICK_SCALE, TargetRow, TickRecord};

use common::{Client, TestServer, token};
use serde_json::json;
use std::path::{Path, PathBuf};

fn reference(dir: &str) -> Vec<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../reference-data/recordings").join(dir);
    let mut v: Vec<PathBuf> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()).collect();
    v.sort();
    v
}

fn first_line(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap().lines().next().unwrap().to_string()
}

/// The trial and tick count of a new import.
fn imported(r: corral_server::files::import::Imported) -> (i64, usize) {
    match r {
        corral_server::files::import::Imported::Trial { trial_id, ticks, .. } => (trial_id, ticks),
        other => panic!("not a new trial: {other:?}"),
    }
}

async fn ticks(pool: &sqlx::SqlitePool, trial: i64) -> Vec<(i64, serde_json::Value, serde_json::Value)> {
    let rows = corral_server::db::store::trial_ticks(pool, trial).await.unwrap();
    rows.into_iter().map(|t| (t.tick as i64, json!(t.herders), json!(t.targets))).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn export_formats_unity_headers_and_the_import_round_trip() {
    let mut s = TestServer::start().await;
    // A human + AA room on the five-target trial 3, and a solo one-target room.
    let aa = s.open_room(json!({ "kind": "human-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 2 })).await;
    let solo = s.open_room(json!({ "kind": "solo", "trials": "1", "countdown_s": 0, "time_limit_s": 1 })).await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&aa, 0)).await;
    let (mut b, _) = Client::join(&s.ws_url(), &token(&solo, 0)).await;
    a.input(1, 0.3).await;
    for c in [&mut a, &mut b] {
        c.until(10.0, |m| matches!(m, corral_protocol::ServerMsg::TrialEnd { .. }).then_some(())).await;
    }
    s.shutdown().await;
    let pool = s.pool().await;
    let out = s.dir.path().join("export");
    let report =
        corral_server::files::export::export(&pool, &[], None, corral_server::files::export::Format::Unity, &out).await.unwrap();
    assert_eq!(report.trials, 2);
    // The Unity headers are the reference recordings' headers.
    let mut files: Vec<PathBuf> = std::fs::read_dir(out.join("unity")).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert_eq!(files.len(), 2);
    let ref_aa = reference("human-aa").into_iter().find(|p| first_line(p).contains("t4run")).unwrap();
    let ref_solo = reference("human-human").into_iter().find(|p| first_line(p).split(',').count() == 23).unwrap();
    let by_room = |room: &serde_json::Value| {
        files.iter().find(|f| f.to_str().unwrap().contains(&format!("session{}__", room["room_id"]))).unwrap().clone()
    };
    assert_eq!(first_line(&by_room(&aa)), first_line(&ref_aa));
    assert_eq!(first_line(&by_room(&solo)), first_line(&ref_solo));
    for f in ["trials.csv", "events.csv", "participants.csv", "codebook.md"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(std::fs::read_to_string(out.join("codebook.md")).unwrap().contains(corral_server::files::export::SCHEMA_VERSION));
    let trials_csv = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    assert_eq!(trials_csv.lines().count(), 3);
    assert!(trials_csv.lines().nth(1).unwrap().contains(",timeout,"));

    // import(export(...)) reproduces every tick.
    let dir2 = tempfile::tempdir().unwrap();
    let pool2 = corral_server::db::store::open(&dir2.path().join("imported.db")).await.unwrap();
    let orig_trials: Vec<(i64, i64)> =
        sqlx::query_as("SELECT id, room_id FROM trials ORDER BY id").fetch_all(&pool).await.unwrap();
    for (trial, room) in orig_trials {
        let f = files.iter().find(|f| f.to_str().unwrap().contains(&format!("session{room}__"))).unwrap();
        let name = f.file_name().unwrap().to_str().unwrap().to_string();
        let (new_trial, rows) =
            imported(corral_server::files::import::import_file(&pool2, &name, &std::fs::read(f).unwrap()).await.unwrap());
        // The outcome comes back too: a timeout stays a timeout (its file name says so).
        let outcome = |pool: sqlx::SqlitePool, id: i64| async move {
            sqlx::query_as::<_, (String,)>("SELECT outcome FROM trials WHERE id = ?").bind(id).fetch_one(&pool).await.unwrap().0
        };
        let (was, now) = (outcome(pool.clone(), trial).await, outcome(pool2.clone(), new_trial).await);
        assert_eq!(was, now, "trial {trial} re-imported from {name}");
        let (a, b) = (ticks(&pool, trial).await, ticks(&pool2, new_trial).await);
        assert_eq!(rows, a.len());
        assert_eq!(a.len(), b.len());
        for ((ta, ha, ga), (tb, hb, gb)) in a.iter().zip(&b) {
            assert_eq!(ta, tb);
            assert_eq!(ga, gb, "targets at tick {ta}: position, velocity, contained exactly");
            for (x, y) in ha.as_array().unwrap().iter().zip(hb.as_array().unwrap()) {
                assert_eq!(x[0], y[0], "herder x at tick {ta}");
                assert_eq!(x[1], y[1], "herder y at tick {ta}");
                let (h1, h2) = (x[2].as_f64().unwrap(), y[2].as_f64().unwrap());
                assert!(corral_sim::geom::wrap(h1 - h2).abs() < 1e-9, "heading at tick {ta}: {h1} vs {h2}");
                if *ta > 0 {
                    // The Unity layout has no herder velocities: the import takes them from
                    // the positions' differences, which the log holds to 1 mm (so to
                    // 2 x 0.5 mm / 20 ms), against the logged velocity's 0.5 mm/s.
                    let bound = (2.0 * 0.5 / TICK_SCALE) / 0.02 + 0.5 / TICK_SCALE + 1e-9;
                    for k in [3, 4] {
                        let (a, b) = (x[k].as_f64().unwrap(), y[k].as_f64().unwrap());
                        assert!((a - b).abs() <= bound, "velocity at tick {ta}: {a} vs {b}");
                    }
                }
            }
        }
    }

    // Tidy: one row per agent per tick.
    let tidy = s.dir.path().join("tidy");
    let r = corral_server::files::export::export(
        &pool,
        &[aa["room_id"].as_i64().unwrap()],
        None,
        corral_server::files::export::Format::Tidy,
        &tidy,
    )
    .await
    .unwrap();
    let herders = std::fs::read_to_string(tidy.join("herder_ticks.csv")).unwrap();
    let targets = std::fs::read_to_string(tidy.join("target_ticks.csv")).unwrap();
    assert_eq!((herders.lines().count() + targets.lines().count()) as u64, r.rows + 2);
    assert_eq!(r.rows, r.ticks * 7, "2 herders + 5 targets per tick");
    assert_eq!(herders.lines().count() as u64, r.ticks * 2 + 1);
    let trial = sqlx::query_as::<_, (i64,)>("SELECT id FROM trials WHERE room_id = ?")
        .bind(aa["room_id"].as_i64().unwrap())
        .fetch_one(&pool)
        .await
        .unwrap()
        .0;
    assert!(herders.lines().nth(1).unwrap().starts_with(&format!("{trial},0,0.0,0,")), "{}", herders.lines().nth(1).unwrap());
    let kinds = std::fs::read_to_string(tidy.join("trial_herders.csv")).unwrap();
    assert!(kinds.contains(&format!("{trial},0,human,p0,")), "{kinds}");
    assert!(kinds.contains(&format!("{trial},1,artificial,hA0,,sca,")), "{kinds}");
    let jl = s.dir.path().join("jsonl");
    let r =
        corral_server::files::export::export(&pool, &[], None, corral_server::files::export::Format::Jsonl, &jl).await.unwrap();
    assert_eq!(std::fs::read_to_string(jl.join("ticks.jsonl")).unwrap().lines().count() as u64, r.ticks);
}

#[tokio::test]
async fn the_reference_recordings_import() {
    let dir = tempfile::tempdir().unwrap();
    let pool = corral_server::db::store::open(&dir.path().join("ref.db")).await.unwrap();
    for f in reference("human-aa").into_iter().chain(reference("human-human")) {
        let text = std::fs::read_to_string(&f).unwrap();
        let name = f.file_name().unwrap().to_str().unwrap();
        let got = corral_server::files::import::import_file(&pool, name, text.as_bytes())
            .await
            .unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let data_rows = text.lines().filter(|l| !l.trim().is_empty()).count() - 1;
        if data_rows == 0 {
            assert_eq!(got, corral_server::files::import::Imported::NoRows, "{name}: a header-only recording");
            continue;
        }
        let (trial, rows) = imported(got);
        assert_eq!(rows, data_rows, "{name}");
        // The first row's player position, Unity z as plane y.
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
        let col = |n: &str| row[header.iter().position(|h| *h == n).unwrap()].parse::<f64>().unwrap();
        let t = ticks(&pool, trial).await;
        let first = &t[0].1[0];
        let (px, pz) = if header.contains(&"p0x") { (col("p0x"), col("p0z")) } else { (col("hA0x"), col("hA0z")) };
        let (x, y) = (first[0].as_f64().unwrap(), first[1].as_f64().unwrap());
        // Logged to 1 mm.
        assert!(
            (x - px).abs() <= 0.5 / TICK_SCALE + 1e-9 && (y - pz).abs() <= 0.5 / TICK_SCALE + 1e-9,
            "{name}: {x}, {y} vs {px}, {pz}"
        );
        let (cond, _): (i64, String) = sqlx::query_as("SELECT condition_trial_id, condition_source FROM trials WHERE id = ?")
            .bind(trial)
            .fetch_one(&pool)
            .await
            .unwrap();
        assert!(name.contains(&format!("trialIdentifier{cond:02}")), "{name}");
    }
    // A broken file is refused with its line and column, and nothing is written.
    let bad = "p0x,p0y,p0z,p0xq,p0yq,p0zq,p0wq,cZxpos,cZy,cZz,time\n1,1,2,0,0,0,1,0,0.2,0,0.0\n1,1,oops,0,0,0,1,0,0.2,0,0.02\n";
    let before: (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trials").fetch_one(&pool).await.unwrap();
    let e = corral_server::files::import::import_file(&pool, "bad.csv", bad.as_bytes()).await.unwrap_err().to_string();
    assert!(e.contains("bad.csv:3: column p0z (`oops`) is not a number"), "{e}");
    let after: (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trials").fetch_one(&pool).await.unwrap();
    assert_eq!(before, after);
}

/// Opt-in (CORRAL_SLOW=1): an hour of 50 Hz two-herder, five-target ticks exports in < 5 s,
/// as CSV and as Parquet (the times are printed: ~0.8 s each on the 2-core CI machine).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_hour_of_ticks_exports_quickly() {
    if std::env::var_os("CORRAL_SLOW").is_none() {
        eprintln!("skipped: set CORRAL_SLOW=1 to run");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let pool = corral_server::db::store::open(&dir.path().join("hour.db")).await.unwrap();
    sqlx::query("INSERT INTO rooms (id, kind, spec, created_at) VALUES (1, 'aa-aa', '{}', 'now')").execute(&pool).await.unwrap();
    sqlx::query("INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, started_at, outcome, ticks) VALUES (1, 1, 0, 'x', 1, 0, 3600, '[{\"kind\":\"artificial\"},{\"kind\":\"artificial\"}]', '{}', 'now', 'timeout', 179999)")
        .execute(&pool)
        .await
        .unwrap();
    let rows: Vec<TickRecord> = (0..180_000u64)
        .map(|tick| {
            let f = tick as f64 * 0.001;
            TickRecord {
                trial_id: 1,
                tick,
                herders: vec![
                    HerderRow(f, -f, 0.5, 5.0, 0.1, None, Some(2)),
                    HerderRow(f + 1.0, f, 1.5, -5.0, 0.2, None, Some(3)),
                ],
                targets: vec![
                    TargetRow(f, 1.0, 0.1, 0.2, false),
                    TargetRow(2.0, f, 0.3, 0.1, false),
                    TargetRow(3.0, 3.0, 0.0, 0.0, true),
                    TargetRow(f, f, 1.0, 1.0, false),
                    TargetRow(-f, 4.0, 0.5, 0.5, false),
                ],
                time_s: None,
            }
        })
        .collect();
    let mut tx = pool.begin().await.unwrap();
    corral_server::db::store::insert_ticks(&mut tx, &rows.iter().collect::<Vec<_>>()).await.unwrap();
    tx.commit().await.unwrap();
    let started = std::time::Instant::now();
    let r = corral_server::files::export::export(
        &pool,
        &[],
        None,
        corral_server::files::export::Format::Tidy,
        &dir.path().join("out"),
    )
    .await
    .unwrap();
    let secs = started.elapsed().as_secs_f64();
    println!("export of one hour (180000 ticks, {} rows): {secs:.2} s", r.rows);
    assert_eq!(r.rows, 180_000 * 7);
    assert!(secs < 5.0, "{secs} s");
    let started = std::time::Instant::now();
    let r = corral_server::files::export::export(
        &pool,
        &[],
        None,
        corral_server::files::export::Format::Parquet,
        &dir.path().join("pq"),
    )
    .await
    .unwrap();
    let secs = started.elapsed().as_secs_f64();
    println!("parquet export of one hour ({} rows): {secs:.2} s", r.rows);
    assert_eq!(r.rows, 180_000 * 7);
    assert!(secs < 5.0, "{secs} s");
}
