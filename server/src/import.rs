//! `corral import`: recordings in the original Unity layout into the database, as
//! trials of an `imported` room, so old data can be replayed and analysed beside new.

use crate::store::now_iso;
use anyhow::Context;
use clap::Args;
use sqlx::SqlitePool;
use std::path::PathBuf;

/// Arguments of `corral import`.
#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The SQLite file (created if missing).
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Recording files (original FirstPersonHerding CSV layout).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
}

/// `trialIdentifierNN` and `trialOrderNN` from an original file name.
fn ids_from_name(name: &str) -> (i64, i64) {
    let grab = |key: &str| {
        name.find(key).and_then(|i| {
            let digits: String = name[i + key.len()..].chars().take_while(char::is_ascii_digit).collect();
            digits.parse().ok()
        })
    };
    (grab("trialIdentifier").unwrap_or(0), grab("trialOrder").map_or(0, |o: i64| (o - 1).max(0)))
}

/// Imports one recording; returns (room id, trial id, rows).
pub async fn import_file(pool: &SqlitePool, name: &str, text: &str) -> anyhow::Result<(i64, i64, usize)> {
    let dt = corral_sim::WorldParams::default().dt;
    let rec = crate::unity::parse(name, text, dt)?;
    let at = now_iso();
    let mut tx = pool.begin().await?;
    let (room,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(id), 0) + 1 FROM rooms").fetch_one(&mut *tx).await?;
    let (trial,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(id), 0) + 1 FROM trials").fetch_one(&mut *tx).await?;
    sqlx::query(
        "INSERT INTO rooms (id, kind, spec, created_at, ended_at, end_reason) VALUES (?, 'imported', ?, ?, ?, 'imported')",
    )
    .bind(room)
    .bind(serde_json::json!({ "source": name }).to_string())
    .bind(&at)
    .bind(&at)
    .execute(&mut *tx)
    .await?;
    let agents: Vec<serde_json::Value> =
        rec.kinds.iter().enumerate().map(|(i, k)| serde_json::json!({ "herder": i, "kind": k })).collect();
    let (cond, order) = ids_from_name(name);
    let n = rec.herders.len();
    let all_in = rec.targets.last().is_some_and(|ts| !ts.is_empty() && ts.iter().all(|t| t.4));
    sqlx::query(
        "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, outcome, end_reason, started_at, ended_at, duration_s, ticks) VALUES (?, ?, ?, ?, ?, 0, ?, ?, '{}', ?, 'imported', ?, ?, ?, ?)",
    )
    .bind(trial)
    .bind(room)
    .bind(order)
    .bind(name)
    .bind(cond)
    .bind(n as f64 * dt)
    .bind(serde_json::Value::Array(agents).to_string())
    .bind(if all_in { "contained" } else { "timeout" })
    .bind(&at)
    .bind(&at)
    .bind(n.saturating_sub(1) as f64 * dt)
    .bind(n.saturating_sub(1) as i64)
    .execute(&mut *tx)
    .await?;
    for (tick, (hs, ts)) in rec.herders.iter().zip(&rec.targets).enumerate() {
        sqlx::query("INSERT INTO ticks (trial_id, tick, herders, targets) VALUES (?, ?, ?, ?)")
            .bind(trial)
            .bind(tick as i64)
            .bind(serde_json::to_string(hs)?)
            .bind(serde_json::to_string(ts)?)
            .execute(&mut *tx)
            .await?;
    }
    tx.commit().await?;
    Ok((room, trial, n))
}

/// Runs `corral import`.
pub async fn run(args: ImportArgs) -> anyhow::Result<()> {
    let pool = crate::store::open(&args.db).await?;
    for f in &args.files {
        let text = std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let name = f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().to_string());
        let (room, trial, rows) = import_file(&pool, &name, &text).await?;
        println!("{}", serde_json::json!({ "file": name, "room_id": room, "trial_id": trial, "ticks": rows }));
    }
    Ok(())
}
