//! The `corral` binary run for real (CLI, SIGTERM, kill -9) and the fuzz-style decoder
//! tests, one module per file, in one test binary (one link instead of four).

mod crash;
mod fuzz;
mod sigterm;
mod simulate_cli;

/// What the log holds of `trial`, read as the store reads it: (ticks, first, last, distinct
/// ticks); (0, -1, -1, 0) if nothing.
pub async fn tick_span(pool: &sqlx::SqlitePool, trial: i64) -> (i64, i64, i64, i64) {
    let ticks = corral_server::db::store::trial_ticks(pool, trial).await.unwrap();
    let distinct: std::collections::BTreeSet<u64> = ticks.iter().map(|t| t.tick).collect();
    let (first, last) = (ticks.first().map_or(-1, |t| t.tick as i64), ticks.last().map_or(-1, |t| t.tick as i64));
    (ticks.len() as i64, first, last, distinct.len() as i64)
}

/// Every tick the log holds (all trials), in trial then tick order.
pub async fn all_ticks(pool: &sqlx::SqlitePool) -> Vec<corral_server::db::store::TickRecord> {
    let trials: Vec<(i64,)> = sqlx::query_as("SELECT id FROM trials ORDER BY id").fetch_all(pool).await.unwrap();
    let mut out = Vec::new();
    for (t,) in trials {
        out.extend(corral_server::db::store::trial_ticks(pool, t).await.unwrap());
    }
    out
}
