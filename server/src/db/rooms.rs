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

/// Every trial of room `room_id`, with what the log holds of it, in id order.
pub async fn logged_trials(pool: &Pool, room_id: i64) -> Result<Vec<LoggedTrial>> {
    Ok(sqlx::query_as(
        "SELECT t.id AS trial_id, COUNT(k.tick) AS tick_rows, MIN(k.tick) AS min_tick, MAX(k.tick) AS max_tick \
         FROM trials t LEFT JOIN ticks k ON k.trial_id = t.id WHERE t.room_id = ? GROUP BY t.id ORDER BY t.id",
    )
    .bind(room_id)
    .fetch_all(pool)
    .await?)
}
