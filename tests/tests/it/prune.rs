//! `corral prune` (`db::prune`): the anonymous API's and the demo room's rooms go with
//! everything logged of them; a study's room, an admin's, and a room still open stay.

use crate::common::TestServer;
use corral_server::db::prune::{PruneKind, PruneReport, prune};
use serde_json::json;
use std::time::Duration;

async fn count(pool: &sqlx::SqlitePool, sql: &str) -> i64 {
    sqlx::query_as::<_, (i64,)>(sql).fetch_one(pool).await.unwrap().0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn prune_deletes_what_no_study_owns_and_nothing_else() {
    let mut s = TestServer::start_with(|c| {
        c.demo_room = true;
        c.log_demo = true;
    })
    .await;
    let public =
        s.open_room(json!({ "kind": "aa-aa", "trials": "3,4", "countdown_s": 0, "inter_trial_s": 0, "time_limit_s": 1 })).await;
    tokio::time::sleep(Duration::from_millis(4200)).await;
    s.shutdown().await;
    let pool = corral_server::db::store::open(&s.db).await.unwrap();
    let public_id = public["room_id"].as_i64().unwrap();
    // A study's room of the same purpose, ended and full of ticks: never pruned.
    sqlx::query("INSERT INTO studies (id, name, source, file, seed, created_at) VALUES (5, 's', 's.toml', '', 0, 'now')")
        .execute(&pool)
        .await
        .unwrap();
    sqlx::query(
        "INSERT INTO rooms (id, kind, purpose, study_id, spec, created_at, ended_at) VALUES (9000, 'aa-aa', 'public', 5, '{}', '2020-01-01T00:00:00Z', 'x')",
    )
    .execute(&pool)
    .await
    .unwrap();
    // One of the public room's two trials (with its events) is the study's instead.
    let (moved,): (i64,) =
        sqlx::query_as("SELECT MIN(id) FROM trials WHERE room_id = ?").bind(public_id).fetch_one(&pool).await.unwrap();
    for sql in ["UPDATE trials SET room_id = 9000 WHERE id = ?", "UPDATE events SET room_id = 9000 WHERE trial_id = ?"] {
        sqlx::query(sql).bind(moved).execute(&pool).await.unwrap();
    }
    let before_ticks = count(&pool, "SELECT COALESCE(SUM(n_ticks), 0) FROM tick_chunks").await;
    let studied = count(
        &pool,
        "SELECT COALESCE(SUM(k.n_ticks), 0) FROM tick_chunks k JOIN trials t ON t.id = k.trial_id WHERE t.room_id = 9000",
    )
    .await;
    // A room still open (not ended) is never taken either.
    sqlx::query(
        "INSERT INTO rooms (id, kind, purpose, spec, created_at) VALUES (9001, 'solo', 'public', '{}', '2020-01-01T00:00:00Z')",
    )
    .execute(&pool)
    .await
    .unwrap();

    // A dry run counts and deletes nothing.
    let dry = prune(&pool, PruneKind::Anonymous, None, true, false, |_, _| {}).await.unwrap();
    assert!(dry.dry_run && dry.rooms == 1 && dry.trials == 1 && dry.ticks >= 40 && dry.events >= 2, "{dry:?}");
    assert_eq!(count(&pool, "SELECT COALESCE(SUM(n_ticks), 0) FROM tick_chunks").await, before_ticks);
    // Rooms created before a time long past: none.
    let old = prune(&pool, PruneKind::Anonymous, Some("2000-01-01T00:00:00Z"), false, false, |_, _| {}).await.unwrap();
    assert_eq!(old.rooms, 0);

    let mut seen = vec![];
    let done = prune(&pool, PruneKind::Anonymous, None, false, false, |d, t| seen.push((d, t))).await.unwrap();
    assert_eq!(
        PruneReport { free_bytes: 0, file_bytes: 0, ..done.clone() },
        PruneReport { free_bytes: 0, file_bytes: 0, dry_run: false, ..dry.clone() },
        "the dry run counted what went"
    );
    assert_eq!(seen, [(1, 1)]);
    assert!(done.free_bytes > 0, "the freed pages are there to reuse: {done:?}");
    assert_eq!(count(&pool, &format!("SELECT COUNT(*) FROM rooms WHERE id = {public_id}")).await, 0);
    assert_eq!(count(&pool, &format!("SELECT COUNT(*) FROM trials WHERE room_id = {public_id}")).await, 0);
    assert_eq!(count(&pool, &format!("SELECT COUNT(*) FROM events WHERE room_id = {public_id}")).await, 0);
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM tick_chunks k LEFT JOIN trials t ON t.id = k.trial_id WHERE t.id IS NULL").await,
        0,
        "no orphan ticks"
    );
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM trial_log l LEFT JOIN trials t ON t.id = l.trial_id WHERE t.id IS NULL").await,
        0
    );
    assert_eq!(
        count(
            &pool,
            "SELECT COALESCE(SUM(k.n_ticks), 0) FROM tick_chunks k JOIN trials t ON t.id = k.trial_id WHERE t.room_id = 9000"
        )
        .await,
        studied,
        "the study's room keeps its ticks"
    );
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM rooms WHERE id IN (9000, 9001)").await, 2);
    // The demo room's logged trials go with --kind demo, and VACUUM gives the space back.
    let demo_ticks = count(&pool, "SELECT COALESCE(SUM(k.n_ticks), 0) FROM tick_chunks k JOIN trials t ON t.id = k.trial_id JOIN rooms r ON r.id = t.room_id WHERE r.purpose = 'demo'").await;
    assert!(demo_ticks >= 50, "{demo_ticks}");
    let demo = prune(&pool, PruneKind::Demo, None, false, true, |_, _| {}).await.unwrap();
    assert!(demo.rooms == 1 && demo.ticks == demo_ticks as u64 && demo.free_bytes == 0, "{demo:?}");
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM rooms WHERE purpose = 'demo'").await, 0);
    let (check,): (String,) =
        sqlx::query_as("PRAGMA foreign_key_check").fetch_optional(&pool).await.unwrap().unwrap_or(("".into(),));
    assert_eq!(check, "", "no row points at a deleted one");
    pool.close().await;
}
