//! The SQLite store: open (WAL) and migrate, recover after a crash, and the single
//! batched writer that every tick, event and trial row goes through.
//!
//! The room tasks never wait on SQLite: they push [`StoreCmd`]s into an unbounded
//! queue (its length is the `writer_backlog` metric); one writer task drains it every
//! `batch_interval` into one transaction, in order. A crash loses at most the batch
//! being gathered.

use crate::core::metrics::Metrics;
use crate::{Error, Result};
use serde::Deserialize;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqlitePool};
use std::path::Path;

mod chunk;
pub use chunk::SCALE as TICK_SCALE;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};

/// ISO-8601 UTC timestamp of now.
pub fn now_iso() -> String {
    time::OffsetDateTime::now_utc().format(&time::format_description::well_known::Rfc3339).unwrap_or_default()
}

/// One herder of a logged tick: `[x, y, heading, vx, vy, keys, target]` (m, rad, m/s;
/// `keys` the human's held keys, `target` the AA's current cow), a JSON array in
/// `ticks.herders`. The one layout of a herder in a tick row: the writer, the export,
/// `corral import` and the replay (which sends the stored rows as they are, typed for the
/// web client as [`corral_protocol::http::ReplayHerder`]) all use this one type.
pub use corral_protocol::http::ReplayHerder as HerderRow;

/// One TA (cow) of a logged tick: `[x, y, vx, vy, contained]`, a JSON array in
/// `ticks.targets`; the replay's [`corral_protocol::http::ReplayTarget`].
pub use corral_protocol::http::ReplayTarget as TargetRow;

/// A tick of a trial, as logged: one row of `ticks`. Written by the store writer (live
/// trials) and by `corral import` (recordings), read by the export
/// ([`crate::db::export::tick_chunk`]); deserializes from the JSON array
/// `[trial_id, tick, herders, targets, time_s]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct TickRecord {
    /// The trial.
    pub trial_id: i64,
    /// World tick (0 = start state).
    pub tick: u64,
    /// Herders: x, y, heading, vx, vy, keys (humans), target (AAs).
    pub herders: Vec<HerderRow>,
    /// TAs: x, y, vx, vy, contained.
    pub targets: Vec<TargetRow>,
    /// The time a recording gave this tick, s (imports); None: `tick` × dt (live trials).
    pub time_s: Option<f64>,
}

/// A new trial row.
#[derive(Clone, Debug)]
pub struct TrialRow {
    pub id: i64,
    pub room_id: i64,
    pub trial_index: u32,
    pub condition_source: String,
    pub condition_trial_id: u32,
    pub seed: u64,
    pub time_limit_s: f64,
    pub agents: serde_json::Value,
    pub params: serde_json::Value,
    pub started_at: String,
}

/// A seat of a new room, as logged (kept for ever: the seat history).
#[derive(Clone, Debug)]
pub struct SeatRow {
    pub herder: u32,
    /// `human` or `artificial`.
    pub kind: String,
    pub token_hash: Option<String>,
    pub policy: Option<String>,
    /// The participant who holds it (participant rooms).
    pub participant_id: Option<i64>,
}

/// Everything the writer writes, in the order it was sent.
#[derive(Debug)]
pub enum StoreCmd {
    /// A room was opened.
    Room {
        id: i64,
        kind: String,
        study_id: Option<i64>,
        /// What the room is for: `public`, `admin`, `demo`, `study`, `demo-flow`.
        purpose: String,
        /// The study block it runs (participant rooms).
        block: Option<crate::core::rooms::BlockInfo>,
        spec: serde_json::Value,
        seats: Vec<SeatRow>,
        at: String,
    },
    /// A room ended.
    RoomEnded { id: i64, reason: String, at: String },
    /// A trial started.
    Trial(Box<TrialRow>),
    /// A tick.
    Tick(TickRecord),
    /// A trial ended.
    TrialEnded { id: i64, outcome: String, reason: Option<String>, duration_s: f64, ticks: u64, at: String },
    /// An event.
    Event { room_id: i64, trial_id: Option<i64>, tick: Option<u64>, kind: String, data: serde_json::Value, at: String },
    /// A seat's attention report for a trial, with the thresholds it went over.
    Attention { trial_id: i64, herder: u32, report: Box<corral_protocol::AttentionReport>, flags: String, at: String },
    /// A client timing sample.
    ClientSample { room_id: i64, herder: Option<u32>, rtt_ms: f64, offset_ms: f64, at: String },
    /// Write everything queued so far, then answer.
    Flush(oneshot::Sender<()>),
}

/// The sending side of the writer queue.
#[derive(Clone)]
pub struct Store {
    tx: mpsc::UnboundedSender<StoreCmd>,
    metrics: Arc<Metrics>,
}

impl Store {
    /// Queues a command; never waits. Returns false if the writer has stopped.
    pub fn send(&self, cmd: StoreCmd) -> bool {
        self.metrics.writer_backlog.inc();
        if self.tx.send(cmd).is_err() {
            self.metrics.writer_backlog.dec();
            self.metrics.writer_lost.inc();
            return false;
        }
        true
    }

    /// Waits until everything queued before this call is committed.
    pub async fn flush(&self) {
        let (tx, rx) = oneshot::channel();
        if self.send(StoreCmd::Flush(tx)) {
            // An error here means the writer stopped, which `send` has already counted
            // as lost: there is nothing left to wait for.
            let _ = rx.await;
        }
    }
}

/// Opens (creating if needed) the SQLite file in WAL mode and applies the migrations.
pub async fn open(path: &Path) -> Result<SqlitePool> {
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        // NORMAL in WAL: a committed transaction survives a process crash.
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true);
    // Migrations on their own connection with foreign keys off, as SQLite's table rebuilds
    // need (https://sqlite.org/lang_altertable.html#otheralter); each runs in a transaction.
    {
        use sqlx::Connection;
        let mut conn = sqlx::SqliteConnection::connect_with(&opts.clone().foreign_keys(false)).await?;
        sqlx::migrate!("../migrations").run_direct(&mut conn).await.map_err(sqlx::Error::from)?;
        conn.close().await?;
    }
    let pool = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await?;
    convert_tick_rows(&pool).await?;
    Ok(pool)
}

/// After a crash: every trial still `running` is marked interrupted, with an event;
/// rooms left open are closed. Returns the trials so marked.
pub async fn recover(pool: &SqlitePool) -> Result<Vec<i64>> {
    let at = now_iso();
    let mut tx = crate::db::begin_write(pool).await?;
    let open: Vec<(i64, i64, i64)> = sqlx::query_as(
        "SELECT t.id, t.room_id, COALESCE((SELECT max_tick FROM trial_log l WHERE l.trial_id = t.id), 0) FROM trials t WHERE t.outcome = 'running'",
    )
    .fetch_all(&mut *tx)
    .await?;
    for (id, room, ticks) in &open {
        // Its duration as a live trial's: the last logged tick times the world's tick length.
        sqlx::query(
            "UPDATE trials SET outcome = 'interrupted', end_reason = 'server_crash', ended_at = ?1, ticks = ?2, \
             duration_s = ?2 * COALESCE(json_extract(params, '$.world.dt'), 0.02) WHERE id = ?3",
        )
        .bind(&at)
        .bind(ticks)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO events (room_id, trial_id, tick, at, kind, data) VALUES (?, ?, NULL, ?, 'trial_interrupted', ?)",
        )
        .bind(room)
        .bind(id)
        .bind(&at)
        .bind(serde_json::json!({"reason": "server_crash", "last_tick_logged": ticks}).to_string())
        .execute(&mut *tx)
        .await?;
    }
    sqlx::query("UPDATE rooms SET ended_at = ?, end_reason = 'server_crash' WHERE ended_at IS NULL")
        .bind(&at)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(open.into_iter().map(|(id, _, _)| id).collect())
}

/// Tables whose ids the server hands out itself (so the tick path never waits for an
/// insert to learn one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdTable {
    Rooms,
    Trials,
}

impl IdTable {
    fn name(self) -> &'static str {
        match self {
            IdTable::Rooms => "rooms",
            IdTable::Trials => "trials",
        }
    }
}

/// Reserves `n` consecutive ids of `table` in the file's allocator (`id_blocks`) and
/// returns the first. Every writer of the file — each server, `corral import` — takes its
/// ids here, so none collides with another's. Never below the table's highest id (a row
/// written by an older version). One statement: atomic under SQLite's write lock, also
/// inside the caller's transaction.
pub async fn reserve_ids<'e, E>(conn: E, table: IdTable, n: i64) -> sqlx::Result<i64>
where
    E: sqlx::Executor<'e, Database = Sqlite>,
{
    let t = table.name();
    let (first,): (i64,) = sqlx::query_as(&format!(
        "INSERT INTO id_blocks (name, next) VALUES ('{t}', (SELECT COALESCE(MAX(id), 0) + 1 FROM {t}) + ?1) \
         ON CONFLICT(name) DO UPDATE SET next = MAX(next, (SELECT COALESCE(MAX(id), 0) + 1 FROM {t})) + ?1 \
         RETURNING next - ?1"
    ))
    .bind(n)
    .fetch_one(conn)
    .await?;
    Ok(first)
}

/// Hands out ids of one table from blocks reserved in the file ([`reserve_ids`]):
/// [`IdAllocator::take`] never waits; a spare block is fetched in the background when
/// half of the current one is used.
pub struct IdAllocator {
    pool: SqlitePool,
    table: IdTable,
    block: i64,
    state: std::sync::Mutex<IdState>,
    runtime: tokio::runtime::Handle,
}

struct IdState {
    next: i64,
    end: i64,
    spare: Option<(i64, i64)>,
    refilling: bool,
}

impl IdAllocator {
    /// Reserves the first block (and a spare) of `table`.
    pub async fn new(pool: SqlitePool, table: IdTable, block: i64) -> sqlx::Result<Arc<Self>> {
        let first = reserve_ids(&pool, table, block).await?;
        let spare = reserve_ids(&pool, table, block).await?;
        Ok(Arc::new(IdAllocator {
            pool,
            table,
            block,
            state: std::sync::Mutex::new(IdState {
                next: first,
                end: first + block,
                spare: Some((spare, spare + block)),
                refilling: false,
            }),
            runtime: tokio::runtime::Handle::current(),
        }))
    }

    /// The next id; None only if the database has refused two blocks in a row (the
    /// caller reports it and starts nothing).
    pub fn take(self: &Arc<Self>) -> Option<i64> {
        let mut s = self.state.lock().unwrap();
        if s.next >= s.end {
            let (a, b) = s.spare.take()?;
            (s.next, s.end) = (a, b);
        }
        let id = s.next;
        s.next += 1;
        if s.spare.is_none() && !s.refilling && s.end - s.next < self.block / 2 {
            s.refilling = true;
            let me = self.clone();
            self.runtime.spawn(async move {
                let got = reserve_ids(&me.pool, me.table, me.block).await;
                let mut s = me.state.lock().unwrap();
                s.refilling = false;
                match got {
                    Ok(first) => s.spare = Some((first, first + me.block)),
                    Err(e) => tracing::error!("cannot reserve {} ids: {e}", me.table.name()),
                }
            });
        }
        Some(id)
    }
}

/// Starts the writer task; it ends when every [`Store`] is dropped, after a last write.
pub fn start_writer(pool: SqlitePool, metrics: Arc<Metrics>, batch_interval: Duration) -> (Store, tokio::task::JoinHandle<()>) {
    let (tx, mut rx) = mpsc::unbounded_channel::<StoreCmd>();
    let store = Store { tx, metrics: metrics.clone() };
    let handle = tokio::spawn(async move {
        let mut batch: Vec<StoreCmd> = Vec::new();
        let mut interval = tokio::time::interval(batch_interval);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let closed = tokio::select! {
                _ = interval.tick() => false,
                cmd = rx.recv() => match cmd {
                    Some(StoreCmd::Flush(done)) => {
                        write_batch(&pool, &mut batch, &metrics).await;
                        // The caller may have stopped waiting; the batch is written either way.
                        let _ = done.send(());
                        continue;
                    }
                    Some(c) => { batch.push(c); continue; }
                    None => true,
                },
            };
            write_batch(&pool, &mut batch, &metrics).await;
            if closed {
                break;
            }
        }
    });
    (store, handle)
}

async fn write_batch(pool: &SqlitePool, batch: &mut Vec<StoreCmd>, metrics: &Metrics) {
    if batch.is_empty() {
        return;
    }
    let n = batch.len() as i64;
    let started = std::time::Instant::now();
    // Retry a failed batch a few times (a busy database); never drop it silently.
    let mut attempt = 0;
    loop {
        match write_all(pool, batch).await {
            Ok(ticks) => {
                metrics.ticks_written.inc_by(ticks);
                break;
            }
            Err(e) if attempt < 5 => {
                attempt += 1;
                tracing::warn!("store batch of {n} failed (attempt {attempt}): {e}; retrying");
                tokio::time::sleep(Duration::from_millis(100 * attempt)).await;
            }
            Err(e) => {
                tracing::error!("store batch of {n} commands lost: {e}");
                metrics.writer_lost.inc_by(n as u64);
                break;
            }
        }
    }
    metrics.writer_batch_seconds.observe(started.elapsed().as_secs_f64());
    metrics.writer_backlog.dec_by(n);
    batch.clear();
}

/// Writes a batch in one transaction; returns the number of tick rows.
async fn write_all(pool: &SqlitePool, batch: &[StoreCmd]) -> Result<u64> {
    let mut tx = pool.begin().await?;
    let mut ticks: Vec<&TickRecord> = Vec::new();
    let mut n_ticks = 0;
    for cmd in batch {
        // The batch's ticks go in together after its other rows: one chunk per trial and
        // batch. (Flushed before each other row, as they were, the client samples and
        // events of 100 rooms cut a batch's ticks into chunks of two ticks: 11.8 B per
        // agent-tick in a 60-minute soak against 9.7 at 10 rooms.) A trial's row comes in
        // an earlier command than its ticks, so it is there for them either way.
        if let StoreCmd::Tick(t) = cmd {
            ticks.push(t);
            continue;
        }
        match cmd {
            StoreCmd::Room { id, kind, study_id, purpose, block, spec, seats, at } => {
                sqlx::query(
                    "INSERT INTO rooms (id, kind, study_id, purpose, block_index, block_name, block_kind, spec, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(id)
                .bind(kind)
                .bind(study_id)
                .bind(purpose)
                .bind(block.as_ref().map(|b| b.index))
                .bind(block.as_ref().map(|b| b.name.as_str()))
                .bind(block.as_ref().map(|b| b.kind.as_str()))
                .bind(spec.to_string())
                .bind(at)
                .execute(&mut *tx)
                .await?;
                for seat in seats {
                    sqlx::query(
                        "INSERT INTO seats (room_id, herder, kind, token_hash, policy, participant_id) VALUES (?, ?, ?, ?, ?, ?)",
                    )
                    .bind(id)
                    .bind(seat.herder)
                    .bind(&seat.kind)
                    .bind(&seat.token_hash)
                    .bind(&seat.policy)
                    .bind(seat.participant_id)
                    .execute(&mut *tx)
                    .await?;
                }
            }
            StoreCmd::RoomEnded { id, reason, at } => {
                sqlx::query("UPDATE rooms SET ended_at = ?, end_reason = ? WHERE id = ?")
                    .bind(at)
                    .bind(reason)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            StoreCmd::Trial(t) => {
                sqlx::query(
                    "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, started_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(t.id)
                .bind(t.room_id)
                .bind(t.trial_index)
                .bind(&t.condition_source)
                .bind(t.condition_trial_id)
                .bind(t.seed as i64)
                .bind(t.time_limit_s)
                .bind(t.agents.to_string())
                .bind(t.params.to_string())
                .bind(&t.started_at)
                .execute(&mut *tx)
                .await?;
            }
            StoreCmd::TrialEnded { id, outcome, reason, duration_s, ticks, at } => {
                sqlx::query(
                    "UPDATE trials SET outcome = ?, end_reason = ?, duration_s = ?, ticks = ?, ended_at = ? WHERE id = ?",
                )
                .bind(outcome)
                .bind(reason)
                .bind(duration_s)
                .bind(*ticks as i64)
                .bind(at)
                .bind(id)
                .execute(&mut *tx)
                .await?;
            }
            StoreCmd::Event { room_id, trial_id, tick, kind, data, at } => {
                sqlx::query("INSERT INTO events (room_id, trial_id, tick, at, kind, data) VALUES (?, ?, ?, ?, ?, ?)")
                    .bind(room_id)
                    .bind(trial_id)
                    .bind(tick.map(|t| t as i64))
                    .bind(at)
                    .bind(kind)
                    .bind(data.to_string())
                    .execute(&mut *tx)
                    .await?;
            }
            StoreCmd::ClientSample { room_id, herder, rtt_ms, offset_ms, at } => {
                sqlx::query("INSERT INTO client_samples (room_id, herder, at, rtt_ms, offset_ms) VALUES (?, ?, ?, ?, ?)")
                    .bind(room_id)
                    .bind(herder)
                    .bind(at)
                    .bind(rtt_ms)
                    .bind(offset_ms)
                    .execute(&mut *tx)
                    .await?;
            }
            StoreCmd::Attention { trial_id, herder, report: r, flags, at } => {
                // OR IGNORE: the room sends one per seat and trial; a repeat never costs
                // the batch (its ticks) the transaction.
                sqlx::query(
                    "INSERT OR IGNORE INTO trial_attention (trial_id, herder, observed_s, hidden_s, hidden_count, blur_s, blur_count, \
                     pointer_lock_lost, longest_idle_s, frames, fps_median, fps_p5, longest_frame_ms, keyboard_layout, flags, received_at) \
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(trial_id)
                .bind(herder)
                .bind(r.observed_s)
                .bind(r.hidden_s)
                .bind(r.hidden_count)
                .bind(r.blur_s)
                .bind(r.blur_count)
                .bind(r.pointer_lock_lost)
                .bind(r.longest_idle_s)
                .bind(r.frames)
                .bind(r.fps_median)
                .bind(r.fps_p5)
                .bind(r.longest_frame_ms)
                .bind(&r.keyboard_layout)
                .bind(flags)
                .bind(at)
                .execute(&mut *tx)
                .await?;
            }
            StoreCmd::Tick(_) | StoreCmd::Flush(_) => {}
        }
    }
    n_ticks += insert_ticks(&mut tx, &ticks).await?;
    tx.commit().await?;
    Ok(n_ticks)
}

/// Writes ticks as compact chunks ([`chunk`]), inside the caller's transaction: the one
/// tick write of the writer (a chunk per trial and batch), of `corral import` and of the
/// conversion of a log written before chunks (runs of up to [`chunk::MAX_TICKS`]). Keeps
/// each trial's `trial_log` row (rows, first and last tick) in the same transaction.
/// Refuses a tick the log already holds (or holds twice in `ticks`), as the old per-tick
/// primary key did. Returns the ticks written.
pub async fn insert_ticks(tx: &mut sqlx::Transaction<'_, Sqlite>, ticks: &[&TickRecord]) -> Result<u64> {
    let mut per_trial: std::collections::BTreeMap<i64, Vec<&TickRecord>> = std::collections::BTreeMap::new();
    for t in ticks {
        per_trial.entry(t.trial_id).or_default().push(t);
    }
    for (trial, mut list) in per_trial {
        list.sort_by_key(|t| t.tick);
        if let Some(w) = list.windows(2).find(|w| w[0].tick == w[1].tick) {
            return Err(Error::invalid(format!("trial {trial}: tick {} written twice", w[0].tick)));
        }
        let (first, last) = (list[0].tick as i64, list[list.len() - 1].tick as i64);
        let (overlap,): (i64,) =
            sqlx::query_as("SELECT COUNT(*) FROM tick_chunks WHERE trial_id = ? AND last_tick >= ? AND first_tick <= ?")
                .bind(trial)
                .bind(first)
                .bind(last)
                .fetch_one(&mut **tx)
                .await?;
        if overlap > 0 {
            // A chunk spanning the range may still miss these very ticks (a gap); look.
            let held = read_ticks(&mut **tx, trial, first - 1, usize::MAX).await?;
            let held: std::collections::HashSet<u64> = held.iter().map(|t| t.tick).take_while(|&k| k as i64 <= last).collect();
            if let Some(t) = list.iter().find(|t| held.contains(&t.tick)) {
                return Err(Error::invalid(format!("trial {trial}: tick {} is already logged", t.tick)));
            }
        }
        sqlx::query(
            "INSERT INTO trial_log (trial_id, tick_rows, min_tick, max_tick) VALUES (?, ?, ?, ?) \
             ON CONFLICT(trial_id) DO UPDATE SET tick_rows = tick_rows + excluded.tick_rows, \
             min_tick = MIN(min_tick, excluded.min_tick), max_tick = MAX(max_tick, excluded.max_tick)",
        )
        .bind(trial)
        .bind(list.len() as i64)
        .bind(first)
        .bind(last)
        .execute(&mut **tx)
        .await?;
        for run in chunk::runs(&list) {
            sqlx::query("INSERT INTO tick_chunks (trial_id, first_tick, last_tick, n_ticks, data) VALUES (?, ?, ?, ?, ?)")
                .bind(trial)
                .bind(run[0].tick as i64)
                .bind(run[run.len() - 1].tick as i64)
                .bind(run.len() as i64)
                .bind(chunk::encode(run))
                .execute(&mut **tx)
                .await?;
        }
    }
    Ok(ticks.len() as u64)
}

/// Up to `limit` ticks of `trial` after tick `after`, in tick order (empty: no more): the
/// one read of the tick log (export, replay, tests). Reads only the chunks it needs.
pub async fn read_ticks<'e, E>(conn: E, trial: i64, after: i64, limit: usize) -> Result<Vec<TickRecord>>
where
    E: sqlx::Executor<'e, Database = Sqlite>,
{
    use futures_util::TryStreamExt;
    let mut out = Vec::new();
    if limit == 0 {
        return Ok(out);
    }
    let mut rows = sqlx::query_as::<_, (i64, Vec<u8>)>(
        "SELECT first_tick, data FROM tick_chunks WHERE trial_id = ? AND last_tick > ? ORDER BY last_tick",
    )
    .bind(trial)
    .bind(after)
    .fetch(conn);
    while let Some((first, data)) = rows.try_next().await? {
        let ticks = chunk::decode(trial, &data)
            .map_err(|e| Error::format(format!("trial {trial}: the tick chunk from tick {first}"), e))?;
        out.extend(ticks.into_iter().filter(|t| t.tick as i64 > after).take(limit - out.len()));
        if out.len() >= limit {
            break;
        }
    }
    Ok(out)
}

/// Every tick of `trial`, in order.
pub async fn trial_ticks<'e, E>(conn: E, trial: i64) -> Result<Vec<TickRecord>>
where
    E: sqlx::Executor<'e, Database = Sqlite>,
{
    read_ticks(conn, trial, i64::MIN, usize::MAX).await
}

/// The ticks the log holds of `trial` (its `trial_log` row; 0 if none).
pub async fn logged_ticks<'e, E>(conn: E, trial: i64) -> Result<i64>
where
    E: sqlx::Executor<'e, Database = Sqlite>,
{
    let n: Option<(i64,)> =
        sqlx::query_as("SELECT tick_rows FROM trial_log WHERE trial_id = ?").bind(trial).fetch_optional(conn).await?;
    Ok(n.map_or(0, |(n,)| n))
}

/// Converts a log written before tick chunks (one JSON row per tick in `ticks`) into
/// chunks, a trial per transaction: interrupted, it resumes where it stopped, and no
/// trial is ever half-converted (its rows leave `ticks` in the transaction that writes
/// its chunks). Drops the emptied `ticks` table. Shows progress on a terminal. Returns
/// the trials converted.
pub async fn convert_tick_rows(pool: &SqlitePool) -> Result<u64> {
    let (legacy,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = 'ticks'").fetch_one(pool).await?;
    if legacy == 0 {
        return Ok(0);
    }
    let trials: Vec<(i64,)> = sqlx::query_as("SELECT DISTINCT trial_id FROM ticks ORDER BY trial_id").fetch_all(pool).await?;
    let bar = (!trials.is_empty()).then(|| {
        tracing::info!("converting the tick log of {} trials to compact chunks", trials.len());
        indicatif::ProgressBar::new(trials.len() as u64).with_style(
            indicatif::ProgressStyle::with_template("converting ticks {bar:30} {pos}/{len} trials ({eta} left)")
                .expect("a valid template"),
        )
    });
    for (trial,) in &trials {
        let mut tx = crate::db::begin_write(pool).await?;
        let rows: Vec<(i64, String, String, Option<f64>)> =
            sqlx::query_as("SELECT tick, herders, targets, time_s FROM ticks WHERE trial_id = ? ORDER BY tick")
                .bind(trial)
                .fetch_all(&mut *tx)
                .await?;
        let mut ticks = Vec::with_capacity(rows.len());
        for (tick, herders, targets, time_s) in rows {
            let what = |part: &str| format!("trial {trial} tick {tick}: {part}");
            ticks.push(TickRecord {
                trial_id: *trial,
                tick: tick as u64,
                herders: serde_json::from_str(&herders).map_err(|e| Error::format(what("herders"), e))?,
                targets: serde_json::from_str(&targets).map_err(|e| Error::format(what("targets"), e))?,
                time_s,
            });
        }
        // Its trial_log row already counts these rows: rewritten, not added to.
        sqlx::query("DELETE FROM trial_log WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?;
        insert_ticks(&mut tx, &ticks.iter().collect::<Vec<_>>()).await?;
        sqlx::query("DELETE FROM ticks WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?;
        tx.commit().await?;
        if let Some(b) = &bar {
            b.inc(1);
        }
    }
    let mut tx = crate::db::begin_write(pool).await?;
    let (left,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM ticks").fetch_one(&mut *tx).await?;
    if left == 0 {
        sqlx::query("DROP TABLE ticks").execute(&mut *tx).await?;
    }
    tx.commit().await?;
    if let Some(b) = bar {
        b.finish_and_clear();
        tracing::info!("converted the tick log of {} trials", trials.len());
    }
    Ok(trials.len() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn temp_db(name: &str) -> (SqlitePool, std::path::PathBuf) {
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
        let path = std::env::temp_dir().join(format!("corral-{name}-{}-{nanos}.db", std::process::id()));
        let pool = open(&path).await.unwrap();
        sqlx::query("INSERT INTO rooms (id, kind, purpose, spec, created_at) VALUES (1, 'solo', 'admin', '{}', 'now')")
            .execute(&pool)
            .await
            .unwrap();
        for id in [7, 8] {
            sqlx::query(
                "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, agents, params, started_at) \
                 VALUES (?, 1, 0, 'x', 1, 0, '[]', '{}', 'now')",
            )
            .bind(id)
            .execute(&pool)
            .await
            .unwrap();
        }
        (pool, path)
    }

    async fn remove(pool: SqlitePool, path: &Path) {
        pool.close().await;
        for ext in ["", "-wal", "-shm"] {
            match std::fs::remove_file(format!("{}{ext}", path.display())) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => panic!("cannot remove {}{ext}: {e}", path.display()),
                _ => {}
            }
        }
    }

    fn at_precision(t: &TickRecord) -> TickRecord {
        let s = chunk::stored;
        TickRecord {
            herders: t.herders.iter().map(|h| HerderRow(s(h.0), s(h.1), s(h.2), s(h.3), s(h.4), h.5, h.6)).collect(),
            targets: t.targets.iter().map(|g| TargetRow(s(g.0), s(g.1), s(g.2), s(g.3), g.4)).collect(),
            ..t.clone()
        }
    }

    #[tokio::test]
    async fn ticks_read_back_at_the_stated_precision_from_any_point() {
        let (pool, path) = temp_db("ticks").await;
        // Live ticks (no recorded time) and imported ones (with one), odd numbers included,
        // two trials interleaved as a writer batch has them.
        let ticks: Vec<TickRecord> = (0..10u64)
            .map(|k| TickRecord {
                trial_id: 7 + (k % 2) as i64,
                tick: k / 2,
                herders: vec![
                    HerderRow(0.1 * k as f64, -1.0 / 3.0, std::f64::consts::PI, 1e-300, -0.0, Some(3), None),
                    HerderRow(2.5, 1e6, 0.0, 0.0, 0.0, None, Some(k as u8)),
                ],
                targets: vec![TargetRow(1.0, 2.0, 3.0, 4.0, k % 4 == 0)],
                time_s: (k >= 4).then_some(0.1 + k as f64 / 3.0),
            })
            .collect();
        let mut tx = pool.begin().await.unwrap();
        let n = insert_ticks(&mut tx, &ticks.iter().collect::<Vec<_>>()).await.unwrap();
        tx.commit().await.unwrap();
        assert_eq!(n, 10);
        let of = |trial: i64| ticks.iter().filter(|t| t.trial_id == trial).map(at_precision).collect::<Vec<_>>();
        let first = read_ticks(&pool, 7, i64::MIN, 3).await.unwrap();
        let rest = read_ticks(&pool, 7, first.last().unwrap().tick as i64, 3).await.unwrap();
        assert_eq!(first.len(), 3);
        assert_eq!([first, rest].concat(), of(7));
        assert_eq!(trial_ticks(&pool, 8).await.unwrap(), of(8));
        assert!(read_ticks(&pool, 7, 4, 3).await.unwrap().is_empty());
        assert!(read_ticks(&pool, 9, i64::MIN, 3).await.unwrap().is_empty());
        assert_eq!(logged_ticks(&pool, 7).await.unwrap(), 5);
        // Recorded times are kept exactly; numbers to the grid.
        assert_eq!(trial_ticks(&pool, 7).await.unwrap()[3].time_s, Some(0.1 + 6.0 / 3.0));
        assert_eq!(trial_ticks(&pool, 7).await.unwrap()[1].herders[0].0, 0.2);
        // A tick logged twice is refused, and the log is as it was.
        let again = ticks[2].clone();
        let mut tx = pool.begin().await.unwrap();
        let e = insert_ticks(&mut tx, &[&again]).await.unwrap_err();
        assert!(e.to_string().contains("already logged"), "{e}");
        drop(tx);
        let mut tx = pool.begin().await.unwrap();
        assert!(insert_ticks(&mut tx, &[&ticks[9], &ticks[9]]).await.is_err());
        drop(tx);
        assert_eq!(trial_ticks(&pool, 7).await.unwrap(), of(7));
        assert_eq!(logged_ticks(&pool, 7).await.unwrap(), 5);
        remove(pool, &path).await;
    }

    #[tokio::test]
    async fn a_damaged_chunk_is_reported_not_misread() {
        let (pool, path) = temp_db("damaged").await;
        sqlx::query("INSERT INTO tick_chunks (trial_id, first_tick, last_tick, n_ticks, data) VALUES (7, 0, 3, 4, x'0203')")
            .execute(&pool)
            .await
            .unwrap();
        let e = trial_ticks(&pool, 7).await.unwrap_err().to_string();
        assert!(e.contains("trial 7") && e.contains("tick chunk"), "{e}");
        remove(pool, &path).await;
    }
}
