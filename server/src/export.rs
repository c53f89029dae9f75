//! `corral export`: the log as files for analysis — tidy long CSV (one row per agent per
//! tick), the original Unity column layout (one file per trial, so the lab's scripts run
//! unchanged), JSON lines, a per-trial summary, events, participants, and a codebook with
//! the schema version. `corral import` reads the Unity layout back (see `import`).

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use sqlx::SqlitePool;
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Version of the export layout; written into every bundle.
pub const SCHEMA_VERSION: &str = "corral-export/1";

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// `ticks.csv`: one row per agent per tick.
    Tidy,
    /// `unity/*.csv`: one file per trial in the original recording layout.
    Unity,
    /// `ticks.jsonl`: one JSON object per tick.
    Jsonl,
}

/// Arguments of `corral export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The SQLite file.
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Only this study's rooms and participants.
    #[arg(long)]
    pub study: Option<i64>,
    /// Only these rooms (repeatable); default: every room.
    #[arg(long = "room")]
    pub rooms: Vec<i64>,
    /// Layout of the tick data.
    #[arg(long, value_enum, default_value = "tidy")]
    pub format: Format,
    /// Folder to write into (created).
    #[arg(long)]
    pub out: PathBuf,
}

/// A trial row, as exported.
#[derive(sqlx::FromRow, Debug, Clone)]
pub struct TrialInfo {
    pub id: i64,
    pub room_id: i64,
    pub trial_index: i64,
    pub condition_source: String,
    pub condition_trial_id: i64,
    pub seed: i64,
    pub time_limit_s: f64,
    pub agents: String,
    pub outcome: String,
    pub end_reason: Option<String>,
    pub started_at: String,
    pub duration_s: Option<f64>,
    pub ticks: Option<i64>,
    /// The model's parameters as the room recorded them (`profile`, `world`, `overrides`).
    pub params: String,
}

/// One tick as stored: herders `[x, y, heading, vx, vy, keys, target]`, targets
/// `[x, y, vx, vy, contained]`.
pub type Herders = Vec<(f64, f64, f64, f64, f64, Option<u8>, Option<u8>)>;
/// See [`Herders`].
pub type Targets = Vec<(f64, f64, f64, f64, bool)>;

/// What an export wrote.
#[derive(Debug, Default, serde::Serialize)]
pub struct ExportReport {
    pub trials: usize,
    pub ticks: u64,
    pub rows: u64,
    pub files: Vec<String>,
}

async fn trials(pool: &SqlitePool, rooms: &[i64]) -> anyhow::Result<Vec<TrialInfo>> {
    let all: Vec<TrialInfo> = sqlx::query_as(
        "SELECT id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, outcome, end_reason, started_at, duration_s, ticks, params FROM trials ORDER BY id",
    )
    .fetch_all(pool)
    .await?;
    Ok(all.into_iter().filter(|t| rooms.is_empty() || rooms.contains(&t.room_id)).collect())
}

/// Herder kinds of a trial (`human` / `artificial`) from its provenance.
pub fn herder_kinds(agents: &str) -> Vec<String> {
    serde_json::from_str::<Vec<serde_json::Value>>(agents)
        .unwrap_or_default()
        .iter()
        .map(|a| a["kind"].as_str().unwrap_or("human").to_string())
        .collect()
}

/// Streams a trial's ticks in order.
async fn for_each_tick(
    pool: &SqlitePool,
    trial: i64,
    mut f: impl FnMut(i64, Herders, Targets) -> anyhow::Result<()>,
) -> anyhow::Result<u64> {
    use futures_util::TryStreamExt;
    let mut rows =
        sqlx::query_as::<_, (i64, String, String)>("SELECT tick, herders, targets FROM ticks WHERE trial_id = ? ORDER BY tick")
            .bind(trial)
            .fetch(pool);
    let mut n = 0;
    while let Some((tick, h, t)) = rows.try_next().await? {
        let herders: Herders = serde_json::from_str(&h).with_context(|| format!("trial {trial} tick {tick}: bad herders"))?;
        let targets: Targets = serde_json::from_str(&t).with_context(|| format!("trial {trial} tick {tick}: bad targets"))?;
        f(tick, herders, targets)?;
        n += 1;
    }
    Ok(n)
}

/// Writes the export bundle: every trial, or those of `rooms` and of `study`.
pub async fn export(
    pool: &SqlitePool,
    rooms: &[i64],
    study: Option<i64>,
    format: Format,
    out: &Path,
) -> anyhow::Result<ExportReport> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut rooms = rooms.to_vec();
    if let Some(s) = study {
        let (exists,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM studies WHERE id = ?").bind(s).fetch_one(pool).await?;
        if exists == 0 {
            bail!("no study {s}");
        }
        let ids: Vec<(i64,)> = sqlx::query_as("SELECT id FROM rooms WHERE study_id = ?").bind(s).fetch_all(pool).await?;
        rooms.extend(ids.into_iter().map(|r| r.0));
        // A study with no rooms yet exports nothing, not everything.
        rooms.push(-1);
    }
    let trials = trials(pool, &rooms).await?;
    let mut report = ExportReport { trials: trials.len(), ..Default::default() };
    let dt = corral_sim::WorldParams::default().dt;
    match format {
        Format::Tidy => {
            let path = out.join("ticks.csv");
            let mut w = BufWriter::with_capacity(1 << 20, std::fs::File::create(&path)?);
            writeln!(
                w,
                "room_id,trial_id,trial_index,condition_trial_id,tick,time_s,agent,kind,x,y,heading_deg,vx,vy,keys,target,contained"
            )?;
            for t in &trials {
                let kinds = herder_kinds(&t.agents);
                let mut rows = 0;
                report.ticks += for_each_tick(pool, t.id, |tick, hs, ts| {
                    let time = tick as f64 * dt;
                    for (i, h) in hs.iter().enumerate() {
                        let kind = kinds.get(i).map_or("human", String::as_str);
                        let keys = h.5.map_or(String::new(), |k| k.to_string());
                        let target = h.6.map_or(String::new(), |k| k.to_string());
                        writeln!(
                            w,
                            "{},{},{},{},{tick},{time:.2},h{i},{kind},{},{},{},{},{},{keys},{target},",
                            t.room_id,
                            t.id,
                            t.trial_index,
                            t.condition_trial_id,
                            h.0,
                            h.1,
                            h.2.to_degrees(),
                            h.3,
                            h.4
                        )?;
                    }
                    for (i, a) in ts.iter().enumerate() {
                        writeln!(
                            w,
                            "{},{},{},{},{tick},{time:.2},t{i},target,{},{},,{},{},,,{}",
                            t.room_id, t.id, t.trial_index, t.condition_trial_id, a.0, a.1, a.2, a.3, a.4
                        )?;
                    }
                    rows += (hs.len() + ts.len()) as u64;
                    Ok(())
                })
                .await?;
                report.rows += rows;
            }
            w.flush()?;
            report.files.push("ticks.csv".into());
        }
        Format::Jsonl => {
            let path = out.join("ticks.jsonl");
            let mut w = BufWriter::with_capacity(1 << 20, std::fs::File::create(&path)?);
            for t in &trials {
                report.ticks += for_each_tick(pool, t.id, |tick, hs, ts| {
                    let v = serde_json::json!({ "trial_id": t.id, "tick": tick, "time_s": tick as f64 * dt, "herders": hs, "targets": ts });
                    serde_json::to_writer(&mut w, &v)?;
                    writeln!(w)?;
                    Ok(())
                })
                .await?;
            }
            report.rows = report.ticks;
            w.flush()?;
            report.files.push("ticks.jsonl".into());
        }
        Format::Unity => {
            let dir = out.join("unity");
            std::fs::create_dir_all(&dir)?;
            for t in &trials {
                let kinds = herder_kinds(&t.agents);
                let name = format!(
                    "FirstPersonHerding_session{}__trialIdentifier{:02}_trialOrder{:02}_trial{}.csv",
                    t.room_id,
                    t.condition_trial_id,
                    t.trial_index + 1,
                    t.id
                );
                let mut w = BufWriter::new(std::fs::File::create(dir.join(&name))?);
                let mut header_written = false;
                report.ticks += for_each_tick(pool, t.id, |tick, hs, ts| {
                    if !header_written {
                        writeln!(w, "{}", crate::unity::header(&kinds, ts.len()))?;
                        header_written = true;
                    }
                    writeln!(w, "{}", crate::unity::row(&kinds, &hs, &ts, tick as f64 * dt))?;
                    Ok(())
                })
                .await?;
                w.flush()?;
                report.files.push(format!("unity/{name}"));
            }
            report.rows = report.ticks;
        }
    }
    write_trials(pool, &trials, out).await?;
    write_events(pool, &trials, out).await?;
    write_participants(pool, study, out).await?;
    write_codebook(out, format)?;
    report.files.extend(["trials.csv", "events.csv", "participants.csv", "codebook.md"].map(String::from));
    Ok(report)
}

/// `trials.csv`: outcome, duration, path lengths and selection orders per herder.
async fn write_trials(pool: &SqlitePool, trials: &[TrialInfo], out: &Path) -> anyhow::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(out.join("trials.csv"))?);
    writeln!(
        w,
        "trial_id,room_id,trial_index,condition_source,condition_trial_id,seed,time_limit_s,outcome,end_reason,started_at,duration_s,ticks,herder_kinds,path_length_m,selection_order,profile"
    )?;
    for t in trials {
        // Path lengths from the logged positions.
        let mut last: Vec<Option<(f64, f64)>> = Vec::new();
        let mut path: Vec<f64> = Vec::new();
        for_each_tick(pool, t.id, |_, hs, _| {
            if last.len() < hs.len() {
                last.resize(hs.len(), None);
                path.resize(hs.len(), 0.0);
            }
            for (i, h) in hs.iter().enumerate() {
                if let Some((x, y)) = last[i] {
                    path[i] += ((h.0 - x).powi(2) + (h.1 - y).powi(2)).sqrt();
                }
                last[i] = Some((h.0, h.1));
            }
            Ok(())
        })
        .await?;
        // Selection order: TAs in the order each herder first engaged them.
        let engaged: Vec<(String,)> =
            sqlx::query_as("SELECT data FROM events WHERE trial_id = ? AND kind = 'engagement_started' ORDER BY id")
                .bind(t.id)
                .fetch_all(pool)
                .await?;
        let mut order: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
        for (d,) in engaged {
            let v: serde_json::Value = serde_json::from_str(&d).unwrap_or_default();
            if let (Some(h), Some(ta)) = (v["herder"].as_u64(), v["target"].as_u64()) {
                let o = order.entry(h).or_default();
                if !o.contains(&ta) {
                    o.push(ta);
                }
            }
        }
        let orders: Vec<String> = (0..path.len() as u64)
            .map(|h| order.get(&h).map_or(String::new(), |o| o.iter().map(u64::to_string).collect::<Vec<_>>().join(" ")))
            .collect();
        let paths: Vec<String> = path.iter().map(|p| format!("{p:.3}")).collect();
        // The rule set (`thesis`, `improved`); empty for trials logged before profiles.
        let profile = serde_json::from_str::<serde_json::Value>(&t.params)
            .ok()
            .and_then(|v| v["profile"].as_str().map(str::to_string))
            .unwrap_or_default();
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.id,
            t.room_id,
            t.trial_index,
            t.condition_source,
            t.condition_trial_id,
            t.seed,
            t.time_limit_s,
            t.outcome,
            t.end_reason.clone().unwrap_or_default(),
            t.started_at,
            t.duration_s.map_or(String::new(), |d| d.to_string()),
            t.ticks.map_or(String::new(), |d| d.to_string()),
            herder_kinds(&t.agents).join(" "),
            paths.join(" "),
            orders.join(" | "),
            profile
        )?;
    }
    w.flush()?;
    Ok(())
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

async fn write_events(pool: &SqlitePool, trials: &[TrialInfo], out: &Path) -> anyhow::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(out.join("events.csv"))?);
    writeln!(w, "event_id,room_id,trial_id,tick,at,kind,data")?;
    let rooms: Vec<i64> = {
        let mut r: Vec<i64> = trials.iter().map(|t| t.room_id).collect();
        r.dedup();
        r
    };
    #[allow(clippy::type_complexity)] // one row of the query
    let events: Vec<(i64, i64, Option<i64>, Option<i64>, String, String, String)> =
        sqlx::query_as("SELECT id, room_id, trial_id, tick, at, kind, data FROM events ORDER BY id").fetch_all(pool).await?;
    for (id, room, trial, tick, at, kind, data) in events {
        if !rooms.contains(&room) {
            continue;
        }
        let opt = |v: Option<i64>| v.map_or(String::new(), |v| v.to_string());
        writeln!(w, "{id},{room},{},{},{at},{kind},{}", opt(trial), opt(tick), csv_field(&data))?;
    }
    w.flush()?;
    Ok(())
}

async fn write_participants(pool: &SqlitePool, study: Option<i64>, out: &Path) -> anyhow::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(out.join("participants.csv"))?);
    writeln!(
        w,
        "participant_id,flow,entry,prolific_pid,study_id,session_id,step,consent_at,age,gender,handedness,gaming,outcome,completion_code,created_at"
    )?;
    #[allow(clippy::type_complexity)] // one row of the query
    let rows: Vec<(i64, String, String, Option<String>, Option<String>, Option<String>, String, Option<String>, Option<String>, Option<String>, Option<String>, Option<String>, String)> = sqlx::query_as(
        "SELECT id, flow, entry, prolific_pid, study_id, session_id, step, consent_at, demographics, outcome, completion_code, comments, created_at FROM participants WHERE ? IS NULL OR corral_study = ? ORDER BY id",
    )
    .bind(study)
    .bind(study)
    .fetch_all(pool)
    .await?;
    for (id, flow, entry, pid, study, session, step, consent, demo, outcome, code, _comments, created) in rows {
        let d: serde_json::Value = demo.as_deref().and_then(|d| serde_json::from_str(d).ok()).unwrap_or_default();
        let s = |v: &serde_json::Value| match v {
            serde_json::Value::Null => String::new(),
            serde_json::Value::String(s) => csv_field(s),
            other => other.to_string(),
        };
        let o = |v: Option<String>| csv_field(&v.unwrap_or_default());
        writeln!(
            w,
            "{id},{flow},{entry},{},{},{},{step},{},{},{},{},{},{},{},{created}",
            o(pid),
            o(study),
            o(session),
            o(consent),
            s(&d["age"]),
            s(&d["gender"]),
            s(&d["handedness"]),
            s(&d["gaming"]),
            o(outcome),
            o(code)
        )?;
    }
    w.flush()?;
    Ok(())
}

fn write_codebook(out: &Path, format: Format) -> anyhow::Result<()> {
    let text = format!(
        "# Corral export codebook\n\nSchema: `{SCHEMA_VERSION}` · format: `{format:?}` · written {}\n\n\
Units: metres on the plane (x, y; Unity's z is y), seconds, degrees for `heading_deg` (Unity yaw: from +y, clockwise),\n\
m/s for velocities. Ticks are 0.02 s (50 Hz); tick 0 is the start state.\n\n\
## ticks.csv (tidy)\n| column | meaning |\n|---|---|\n\
| room_id | room the trial ran in |\n| trial_id | trial (see trials.csv) |\n| trial_index | position in the room's run, 0-based |\n\
| condition_trial_id | trial_id in the condition file |\n| tick | tick, 0-based |\n| time_s | tick x 0.02 |\n\
| agent | h0, h1 = herder slots; t0..t4 = target agents |\n| kind | human, artificial, target |\n| x, y | position, m |\n\
| heading_deg | herder yaw, degrees |\n| vx, vy | velocity, m/s |\n| keys | held keys of a human (W=1, A=2, S=4, D=8) |\n\
| target | the AA's current target (index of t*), empty when none |\n| contained | target in the CZ and at rest (true/false) |\n\n\
## ticks.jsonl\nOne object per tick: `trial_id`, `tick`, `time_s`, `herders` [[x, y, heading_rad, vx, vy, keys, target]], `targets` [[x, y, vx, vy, contained]].\n\n\
## unity/*.csv\nThe original FirstPersonHerding layout: `p*` = human players, `hA*` = artificial herders (x, y = height, z, rotation\n\
quaternion xq..wq), `t*` = targets (position, rotation, velocity xv..zv, `ct` = contained, `run` = escaped since contained),\n\
`cZxpos, cZy, cZz` = containment zone, `time` = seconds. Plane y is Unity z.\n\n\
## trials.csv\ntrial_id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, outcome (contained | timeout |\n\
interrupted), end_reason, started_at (UTC), duration_s, ticks (last tick), herder_kinds, path_length_m (per herder, space-separated),\n\
selection_order (per herder `|`-separated: target indices in the order first engaged within 10 m), profile (the model's\n\
rules the trial ran under: thesis | improved; see docs/model.md).\n\n\
## events.csv\nevent_id, room_id, trial_id, tick, at (UTC), kind (engagement_started, engagement_ended, contained, escaped, target_changed,\n\
trial_started, trial_ended, trial_interrupted, seat_connected, seat_disconnected, seat_reconnected, paused, resumed, stall, room_opened,\n\
room_finished), data (JSON).\n\n\
## participants.csv\nparticipant_id, flow, entry (link | prolific), prolific_pid, study_id, session_id, step, consent_at, age, gender,\n\
handedness, gaming (video-game frequency), outcome, completion_code, created_at.\n",
        crate::store::now_iso()
    );
    std::fs::write(out.join("codebook.md"), text)?;
    Ok(())
}

/// Runs `corral export`.
pub async fn run(args: ExportArgs) -> anyhow::Result<()> {
    if !args.db.is_file() {
        bail!("no database at {}", args.db.display());
    }
    let pool = crate::store::open(&args.db).await?;
    let started = std::time::Instant::now();
    let report = export(&pool, &args.rooms, args.study, args.format, &args.out).await?;
    let mut v = serde_json::to_value(&report)?;
    v["seconds"] = serde_json::json!(started.elapsed().as_secs_f64());
    v["out"] = serde_json::json!(args.out.display().to_string());
    println!("{v}");
    Ok(())
}
