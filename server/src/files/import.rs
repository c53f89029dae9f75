//! `corral import`: recordings in the original Unity layout into the database, as
//! trials of an `imported` room, so old data can be replayed and analysed beside new.
//!
//! Each file is one transaction, keyed by the SHA-256 of its bytes: importing it again is
//! a no-op, a failed file leaves nothing behind and the others still go in. Ids come from
//! the file's shared allocator ([`crate::db::store::reserve_ids`]), so a server may be writing
//! to the same database meanwhile. Times are the recording's own (`time` per row, kept with
//! each tick); the outcome is what the data shows: `contained` if every cow is contained
//! in the last row, else `not_contained` (a recording does not say whether its trial timed
//! out or was stopped); the time limit is not known.

use crate::db::store::{IdTable, now_iso, reserve_ids};
use anyhow::Context;
use clap::Args;
use sha2::Digest;
use sqlx::{QueryBuilder, Sqlite, SqlitePool};
use std::path::{Path, PathBuf};

/// Largest recording file read (an hour at 50 Hz of five cows and two herders is ~60 MB).
pub const MAX_RECORDING_BYTES: u64 = 256 << 20;

/// Arguments of `corral import`.
#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The SQLite file (created if missing). A running server may be using it.
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Recording files (original FirstPersonHerding CSV layout) or folders of them
    /// (every `*.csv` below, in name order).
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

/// What importing one file did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Imported {
    /// A new trial.
    Trial { room_id: i64, trial_id: i64, ticks: usize },
    /// A header without rows: recorded (so it is not read again), no trial.
    NoRows,
    /// This file (same bytes) was imported before.
    AlreadyImported { room_id: Option<i64>, trial_id: Option<i64> },
}

/// Imports one recording in one transaction.
pub async fn import_file(pool: &SqlitePool, name: &str, bytes: &[u8]) -> anyhow::Result<Imported> {
    let sha = hex::encode(sha2::Sha256::digest(bytes));
    let text = std::str::from_utf8(bytes).with_context(|| format!("{name}: not UTF-8 text"))?;
    let dt = corral_sim::WorldParams::default().dt;
    // Parse before touching the database: a broken file changes nothing.
    let rec = crate::files::unity::parse(name, text, dt)?;
    let at = now_iso();
    let mut tx = pool.begin().await?;
    let seen: Option<(Option<i64>, Option<i64>)> =
        sqlx::query_as("SELECT room_id, trial_id FROM imports WHERE sha256 = ?").bind(&sha).fetch_optional(&mut *tx).await?;
    if let Some((room_id, trial_id)) = seen {
        return Ok(Imported::AlreadyImported { room_id, trial_id });
    }
    let n = rec.herders.len();
    if n == 0 {
        sqlx::query(
            "INSERT INTO imports (sha256, file_name, room_id, trial_id, rows, imported_at) VALUES (?, ?, NULL, NULL, 0, ?)",
        )
        .bind(&sha)
        .bind(name)
        .bind(&at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        return Ok(Imported::NoRows);
    }
    let room = reserve_ids(&mut *tx, IdTable::Rooms, 1).await?;
    let trial = reserve_ids(&mut *tx, IdTable::Trials, 1).await?;
    let kind = if rec.kinds.iter().all(|k| k == "human") {
        if rec.kinds.len() == 1 { "solo" } else { "human-human" }
    } else if rec.kinds.iter().all(|k| k == "artificial") {
        "aa-aa"
    } else {
        "human-aa"
    };
    sqlx::query(
        "INSERT INTO rooms (id, kind, purpose, spec, created_at, ended_at, end_reason) VALUES (?, 'imported', 'imported', ?, ?, ?, 'imported')",
    )
    .bind(room)
    .bind(serde_json::json!({ "source": name, "sha256": sha, "recorded_kind": kind }).to_string())
    .bind(&at)
    .bind(&at)
    .execute(&mut *tx)
    .await?;
    for (i, k) in rec.kinds.iter().enumerate() {
        sqlx::query("INSERT INTO seats (room_id, herder, kind) VALUES (?, ?, ?)")
            .bind(room)
            .bind(i as i64)
            .bind(k)
            .execute(&mut *tx)
            .await?;
    }
    let agents: Vec<serde_json::Value> =
        rec.kinds.iter().enumerate().map(|(i, k)| serde_json::json!({ "herder": i, "kind": k })).collect();
    let (cond, order) = ids_from_name(name);
    let all_in = rec.targets.last().is_some_and(|ts| !ts.is_empty() && ts.iter().all(|t| t.4));
    let duration = rec.times.last().copied().unwrap_or(0.0) - rec.times.first().copied().unwrap_or(0.0);
    sqlx::query(
        "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, outcome, end_reason, started_at, ended_at, duration_s, ticks) VALUES (?, ?, ?, ?, ?, 0, NULL, ?, '{}', ?, 'imported', ?, ?, ?, ?)",
    )
    .bind(trial)
    .bind(room)
    .bind(order)
    .bind(name)
    .bind(cond)
    .bind(serde_json::Value::Array(agents).to_string())
    .bind(if all_in { "contained" } else { "not_contained" })
    .bind(&at)
    .bind(&at)
    .bind(duration)
    .bind(n.saturating_sub(1) as i64)
    .execute(&mut *tx)
    .await?;
    let rows: Vec<(usize, String, String, f64)> = rec
        .herders
        .iter()
        .zip(&rec.targets)
        .zip(&rec.times)
        .enumerate()
        .map(|(tick, ((hs, ts), time))| Ok((tick, serde_json::to_string(hs)?, serde_json::to_string(ts)?, *time)))
        .collect::<anyhow::Result<_>>()?;
    for chunk in rows.chunks(400) {
        let mut qb: QueryBuilder<Sqlite> = QueryBuilder::new("INSERT INTO ticks (trial_id, tick, herders, targets, time_s) ");
        qb.push_values(chunk, |mut b, (tick, h, t, time)| {
            b.push_bind(trial).push_bind(*tick as i64).push_bind(h).push_bind(t).push_bind(time);
        });
        qb.build().execute(&mut *tx).await?;
    }
    sqlx::query("INSERT INTO imports (sha256, file_name, room_id, trial_id, rows, imported_at) VALUES (?, ?, ?, ?, ?, ?)")
        .bind(&sha)
        .bind(name)
        .bind(room)
        .bind(trial)
        .bind(n as i64)
        .bind(&at)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(Imported::Trial { room_id: room, trial_id: trial, ticks: n })
}

/// The files named: files as given, folders walked for `*.csv` (sorted).
fn expand(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("cannot read {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out)?;
            } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() { walk(p, &mut out)? } else { out.push(p.clone()) }
    }
    Ok(out)
}

/// Runs `corral import`: one JSON line per file; a file that cannot be imported is
/// reported and the others still go in; the exit status says whether any failed.
pub async fn run(args: ImportArgs) -> anyhow::Result<()> {
    let pool = crate::db::store::open(&args.db).await?;
    let files = expand(&args.files)?;
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} files {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut failed = 0;
    for f in &files {
        let name = f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().to_string());
        let result = match std::fs::metadata(f) {
            Ok(m) if m.len() > MAX_RECORDING_BYTES => {
                Err(anyhow::anyhow!("{name}: {} bytes; the limit is {MAX_RECORDING_BYTES}", m.len()))
            }
            Ok(_) => match std::fs::read(f) {
                Ok(bytes) => import_file(&pool, &name, &bytes).await,
                Err(e) => Err(anyhow::anyhow!("cannot read {}: {e}", f.display())),
            },
            Err(e) => Err(anyhow::anyhow!("cannot read {}: {e}", f.display())),
        };
        let line = match result {
            Ok(r) => {
                let mut v = serde_json::to_value(&r)?;
                v["file"] = serde_json::json!(name);
                v
            }
            Err(e) => {
                failed += 1;
                serde_json::json!({ "file": name, "status": "failed", "error": format!("{e:#}") })
            }
        };
        bar.suspend(|| println!("{line}"));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if failed > 0 {
        anyhow::bail!("{failed} of {} files could not be imported (see above); the others are in", files.len());
    }
    Ok(())
}
