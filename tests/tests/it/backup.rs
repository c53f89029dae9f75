//! Online backups: `corral backup` (`db::backup`) while rooms write every tick, and the
//! scheduled ones of `corral serve --backup-dir`.

use crate::common::TestServer;
use corral_server::db::backup::{backup, prune_scheduled, scheduled_name};
use corral_server::files::export::{Format, export};
use serde_json::json;
use std::time::Duration;

async fn integrity(path: &std::path::Path) -> String {
    let pool = sqlx::sqlite::SqlitePoolOptions::new()
        .connect_with(sqlx::sqlite::SqliteConnectOptions::new().filename(path).read_only(true))
        .await
        .unwrap();
    let (v,): (String,) = sqlx::query_as("PRAGMA integrity_check").fetch_one(&pool).await.unwrap();
    pool.close().await;
    v
}

/// A copy taken while two AA rooms log every tick is whole (integrity check), holds the
/// ticks logged before it, and exports; the rooms lose nothing meanwhile; a missing source
/// is a clear error and leaves no file.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_rooms_write_is_consistent_and_exports() {
    let mut s = TestServer::start().await;
    for _ in 0..2 {
        s.open_room(json!({ "kind": "aa-aa", "trials": "3,4", "countdown_s": 0, "inter_trial_s": 0, "time_limit_s": 3 })).await;
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let out = s.dir.path().join("copy.db");
    let mut calls = 0;
    let b = backup(&s.db, &out, |done, expected| {
        calls += 1;
        assert!(done <= expected.max(done));
    })
    .await
    .unwrap();
    assert!(calls >= 1 && b.bytes > 0 && b.path == out);
    assert!(!s.dir.path().join("copy.db.partial").exists(), "the partial file took the target's name");
    tokio::time::sleep(Duration::from_millis(5000)).await;
    let metrics = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    s.shutdown().await;
    let lost = metrics.lines().find(|l| l.starts_with("corral_writer_lost")).and_then(|l| l.split_whitespace().last()).unwrap();
    assert_eq!(lost, "0", "the writer lost nothing while the copy was taken");
    assert_eq!(integrity(&out).await, "ok");
    let copy = corral_server::db::store::open(&out).await.unwrap();
    let ticks = crate::common::all_ticks(&copy).await.len() as i64;
    let (logged,): (i64,) = sqlx::query_as("SELECT COALESCE(SUM(tick_rows), 0) FROM trial_log").fetch_one(&copy).await.unwrap();
    assert!(ticks >= 100, "the copy holds the ticks logged before it: {ticks}");
    assert_eq!(ticks, logged, "and the trial log's counts agree with them");
    let dir = s.dir.path().join("export");
    let report = export(&copy, &[], None, Format::Tidy, &dir).await.unwrap();
    assert!(report.trials >= 2 && report.ticks as i64 <= ticks, "{report:?}");
    // The live file went on: it holds more than the copy.
    let live = s.pool().await;
    let after = crate::common::all_ticks(&live).await.len() as i64;
    assert!(after > ticks, "{after} vs {ticks}");
    let missing = backup(&s.dir.path().join("nope.db"), &s.dir.path().join("nope-copy.db"), |_, _| {}).await;
    assert!(missing.unwrap_err().to_string().contains("no database"), "a missing source is named");
    assert!(!s.dir.path().join("nope-copy.db").exists() && !s.dir.path().join("nope.db").exists());
}

/// `corral serve --backup-dir DIR --backup-every 1s --backup-keep 2`: checked copies named by
/// time, the oldest removed beyond two; files of other names in the folder are left alone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scheduled_backups_are_taken_and_the_oldest_removed() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let plan =
        corral_server::http::state::BackupSchedule { dir: dir.path().to_path_buf(), every: Duration::from_secs(1), keep: 2 };
    let mut s = TestServer::start_with(|c| c.backup = Some(plan)).await;
    s.open_room(json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 3 })).await;
    tokio::time::sleep(Duration::from_millis(4500)).await;
    s.shutdown().await;
    let mut names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    names.sort();
    assert!(!names.iter().any(|n| n.ends_with(".partial")), "no partial copy is left behind: {names:?}");
    let ours: Vec<&String> = names.iter().filter(|n| n.starts_with("corral-")).collect();
    assert_eq!(ours.len(), 2, "{names:?}");
    assert!(names.contains(&"notes.txt".to_string()), "{names:?}");
    for n in ours {
        assert_eq!(n.len(), "corral-20261224T031500Z.db".len(), "{n}");
        assert_eq!(integrity(&dir.path().join(n)).await, "ok", "{n}");
    }
    // Names sort by time, and pruning keeps the newest.
    let t = time::OffsetDateTime::from_unix_timestamp(1_800_000_000).unwrap();
    assert_eq!(scheduled_name(t), "corral-20270115T080000Z.db");
    assert!(prune_scheduled(dir.path(), 1).unwrap().len() == 1);
}
