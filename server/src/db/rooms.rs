//! Rooms as the log holds them.

use crate::Result;
use crate::db::Pool;

/// What the log holds of one trial of a room: tick rows, first and last tick.
#[derive(Debug, sqlx::FromRow)]
pub struct LoggedTrial {
    pub trial_id: i64,
    pub tick_rows: i64,
    pub min_tick: Option<i64>,
    pub max_tick: Option<i64>,
}

/// The query of [`logged_trials`]: one `trial_log` row per trial of the room (kept by every
/// tick write), never the ticks themselves, so it costs the same however long the log.
pub const LOGGED_TRIALS_SQL: &str = "SELECT trials.id AS trial_id, COALESCE(trial_log.tick_rows, 0) AS tick_rows, \
     trial_log.min_tick AS min_tick, trial_log.max_tick AS max_tick FROM trials \
     LEFT JOIN trial_log ON trial_log.trial_id = trials.id WHERE trials.room_id = ? ORDER BY trials.id";

/// Every trial of room `room_id`, with what the log holds of it, in id order.
pub async fn logged_trials(pool: &Pool, room_id: i64) -> Result<Vec<LoggedTrial>> {
    Ok(sqlx::query_as(LOGGED_TRIALS_SQL).bind(room_id).fetch_all(pool).await?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::store::{HerderRow, TargetRow, TickRecord, insert_ticks};

    /// Room health's per-trial counts come from `trial_log`, kept by every tick write: the
    /// same numbers as counting the rows, and a query plan that never touches `ticks`.
    #[tokio::test]
    async fn logged_trials_are_counted_as_written_without_reading_the_ticks() {
        let dir = tempfile::tempdir().unwrap();
        let pool = crate::db::store::open(&dir.path().join("corral.db")).await.unwrap();
        sqlx::query("INSERT INTO rooms (id, kind, purpose, spec, created_at) VALUES (1, 'solo', 'admin', '{}', 'now')")
            .execute(&pool)
            .await
            .unwrap();
        for id in [7, 8, 9] {
            sqlx::query(
                "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, agents, params, started_at) \
                 VALUES (?, 1, 0, 'x', 1, 0, '[]', '{}', 'now')",
            )
            .bind(id)
            .execute(&pool)
            .await
            .unwrap();
        }
        let tick = |trial_id, tick| TickRecord {
            trial_id,
            tick,
            herders: vec![HerderRow(0.0, 0.0, 0.0, 0.0, 0.0, None, None)],
            targets: vec![TargetRow(1.0, 2.0, 0.0, 0.0, false)],
            time_s: None,
        };
        // Two batches for trial 7 (as the writer commits them), one mixed batch, none for 9.
        let batches: [Vec<TickRecord>; 3] = [
            (0..600).map(|k| tick(7, k)).collect(),
            (600..750).map(|k| tick(7, k)).collect(),
            (3..10).map(|k| tick(8, k)).chain((750..760).map(|k| tick(7, k))).collect(),
        ];
        for b in &batches {
            let mut tx = pool.begin().await.unwrap();
            insert_ticks(&mut tx, &b.iter().collect::<Vec<_>>()).await.unwrap();
            tx.commit().await.unwrap();
        }
        let got: Vec<_> = logged_trials(&pool, 1)
            .await
            .unwrap()
            .into_iter()
            .map(|t| (t.trial_id, t.tick_rows, t.min_tick, t.max_tick))
            .collect();
        assert_eq!(got, [(7, 760, Some(0), Some(759)), (8, 7, Some(3), Some(9)), (9, 0, None, None)]);
        // A tick written twice is refused with its batch, and the counts stay as they were.
        let mut tx = pool.begin().await.unwrap();
        assert!(insert_ticks(&mut tx, &[&tick(8, 20), &tick(8, 5)]).await.is_err());
        drop(tx);
        assert_eq!(logged_trials(&pool, 1).await.unwrap()[1].tick_rows, 7);
        // Chunks put into `tick_chunks` behind the writer's back are not seen: the counts are
        // `trial_log`'s, never a count of the ticks (which would grow with the log).
        sqlx::query("INSERT INTO tick_chunks (trial_id, first_tick, last_tick, n_ticks, data) VALUES (9, 0, 1, 2, x'01')")
            .execute(&pool)
            .await
            .unwrap();
        assert_eq!(logged_trials(&pool, 1).await.unwrap()[2].tick_rows, 0);
        let plan: Vec<(i64, i64, i64, String)> =
            sqlx::query_as(&format!("EXPLAIN QUERY PLAN {LOGGED_TRIALS_SQL}")).bind(1).fetch_all(&pool).await.unwrap();
        let plan: Vec<&str> = plan.iter().map(|r| r.3.as_str()).collect();
        // Tables unaliased, so the plan names them: index look-ups only, never a scan.
        assert!(
            plan.iter().all(|l| !l.contains("ticks") && !l.contains("tick_chunks") && l.starts_with("SEARCH")),
            "room health reads no tick rows: {plan:?}"
        );
        assert!(plan.iter().any(|l| l.starts_with("SEARCH trial_log")), "{plan:?}");
        pool.close().await;
    }
}
