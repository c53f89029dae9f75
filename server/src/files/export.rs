//! `corral export`: the log as files for analysis, with fixed column types whatever the
//! data (declared in `codebook.json` / `codebook.md`, see [`crate::files::codebook`]):
//! - `trials.csv` (one row per trial: room, study block, condition, outcome),
//!   `trial_herders.csv` (per trial and herder: kind, participant, policy, model and its
//!   SHA-256, parameters, path length), `selection.csv` (per herder the cows in the order
//!   first engaged), `participants.csv`, `participant_trials.csv` (one row per participant
//!   × trial: condition, AA partner, outcome), `events.csv`;
//! - the ticks: tidy (`herder_ticks.csv`, `target_ticks.csv`), JSON lines, or the original
//!   Unity layout (one file per trial; `--layout original` for the original folders).
//!
//! What is exported: every room except the demo room, or the rooms named, or a study's;
//! optionally a time range; participants only of the exported rooms (or study). Reading
//! ticks is one pass per trial that feeds every output.

use crate::db::Pool;
use crate::db::export::{ParticipantRow, SeatHolder};
use crate::db::store::{HerderRow, TargetRow};
use crate::error::Context;
use crate::files::codebook::{self, SCHEMA_VERSION as CODEBOOK_VERSION};
use crate::files::table::Table;
use crate::{Error, Result};
use clap::ValueEnum;
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub use crate::db::export::TrialInfo;

/// Version of the export layout; written into every bundle.
pub const SCHEMA_VERSION: &str = CODEBOOK_VERSION;

/// Influence distance of the engagement rule (and of Unity's `tKrun`), m.
pub const ENGAGEMENT_RADIUS_M: f64 = 10.0;

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// `herder_ticks.csv` and `target_ticks.csv`: one row per herder / cow per tick.
    Tidy,
    /// `unity/`: one file per trial in the original recording layout.
    Unity,
    /// `ticks.jsonl`: one JSON object per tick.
    Jsonl,
    /// Every table of the tidy format as Parquet (`herder_ticks.parquet`, `trials.parquet`,
    /// ...; pandas/pyarrow, polars, DuckDB, R's arrow), with the codebook's types.
    Parquet,
}

/// Folder layout of the Unity format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Default)]
pub enum Layout {
    /// `unity/FirstPersonHerding_session{room}__trialIdentifier…_trial{id}.csv`.
    #[default]
    Flat,
    /// The folders the authors' analysis scripts read (their repository's `Scripts/`),
    /// files named as Unity named them:
    /// `RAW_EXPERIMENT_DATA/HUMAN-AA_TEAM/{AA}/HumanPlayer{0|1}/Session{1|2|3}{room}/ExperimentData/`
    /// (human-AA; 0|1: the HumanAA condition file played, `…-HumanPlayer1|2`; the series
    /// digit their scripts read as the AA: 1 heuristic, 2 human-sensitive, 3 self-play),
    /// `RAW_EXPERIMENT_DATA/TWO-HUMAN_HAs/Session{room}/ExperimentData/` (human-human),
    /// `RAW_EXPERIMENT_DATA/SOLO/Session{room}/ExperimentData/` (solo),
    /// `OtherResults/AA-AA_SimulationData/{AA}/Session{room}/ExperimentData/` (AA-AA).
    Original,
}

/// What to export.
#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// Only these rooms (empty: all but the demo room).
    pub rooms: Vec<i64>,
    /// Only this study.
    pub study: Option<i64>,
    /// Trials started at or after (RFC 3339).
    pub since: Option<String>,
    /// Trials started before (RFC 3339).
    pub until: Option<String>,
    /// The demo room too.
    pub include_demo: bool,
    /// Unity: unfinished trials too.
    pub include_unfinished: bool,
    /// Tick layout.
    pub format: Option<Format>,
    /// Unity folders.
    pub layout: Layout,
}

/// What an export wrote.
#[derive(Debug, Default, serde::Serialize)]
pub struct ExportReport {
    pub trials: usize,
    pub ticks: u64,
    pub rows: u64,
    pub participants: usize,
    pub files: Vec<String>,
}

/// Herder kinds of a trial (`human` / `artificial`) from its provenance.
pub fn herder_kinds(agents: &str) -> Vec<String> {
    serde_json::from_str::<Vec<serde_json::Value>>(agents)
        .unwrap_or_default()
        .iter()
        .map(|a| a["kind"].as_str().unwrap_or("human").to_string())
        .collect()
}

fn check_time(name: &str, v: &Option<String>) -> Result<()> {
    if let Some(t) = v {
        time::OffsetDateTime::parse(t, &time::format_description::well_known::Rfc3339)
            .map_err(|e| Error::invalid(format!("--{name} `{t}` is not an RFC 3339 time such as 2026-12-01T00:00:00Z: {e}")))?;
    }
    Ok(())
}

/// The rooms selected, and the trials in them.
async fn select(pool: &Pool, o: &ExportOptions) -> Result<Vec<TrialInfo>> {
    check_time("since", &o.since)?;
    check_time("until", &o.until)?;
    if let Some(s) = o.study
        && !crate::db::export::study_exists(pool, s).await?
    {
        return Err(Error::NotFound(format!("no study {s}")));
    }
    for &r in &o.rooms {
        if !crate::db::export::room_exists(pool, r).await? {
            return Err(Error::NotFound(format!("no room {r}")));
        }
    }
    let all = crate::db::export::trials(pool).await?;
    let at = |s: &str| time::OffsetDateTime::parse(s, &time::format_description::well_known::Rfc3339).ok();
    let since = o.since.as_deref().and_then(at);
    let until = o.until.as_deref().and_then(at);
    Ok(all
        .into_iter()
        .filter(|t| if o.rooms.is_empty() { o.include_demo || t.purpose != "demo" } else { o.rooms.contains(&t.room_id) })
        .filter(|t| o.study.is_none_or(|s| t.study_id == Some(s)))
        .filter(|t| {
            let started = at(&t.started_at);
            since.is_none_or(|s| started.is_some_and(|t| t >= s)) && until.is_none_or(|u| started.is_some_and(|t| t < u))
        })
        .collect())
}

/// Writes the export bundle: every trial (but the demo room's), or those of `rooms` and
/// The `age` and `age_withheld` cells of an answer: a number as whole years; "prefer not
/// to say" (any answer that is not a number) as a blank and `true`; no answer, both blank.
pub fn age_cells(answer: &serde_json::Value) -> (Option<i64>, Option<bool>) {
    match answer {
        serde_json::Value::Null => (None, None),
        serde_json::Value::Number(n) => (n.as_i64().or_else(|| n.as_f64().map(|f| f.round() as i64)), Some(false)),
        _ => (None, Some(true)),
    }
}

/// of `study`, in `format`.
pub async fn export(pool: &Pool, rooms: &[i64], study: Option<i64>, format: Format, out: &Path) -> Result<ExportReport> {
    let o = ExportOptions { rooms: rooms.to_vec(), study, format: Some(format), ..Default::default() };
    export_with(pool, &o, out).await
}

/// Per trial, from its ticks: path lengths and the engagement order (per herder, the
/// cows in the order each first became the nearest cow within 10 m — the rule of the
/// thesis' analyses; see `codebook`).
#[derive(Default)]
struct TrialStats {
    last: Vec<Option<(f64, f64)>>,
    path: Vec<f64>,
    /// Per herder: (target, first tick).
    order: Vec<Vec<(usize, i64)>>,
}

impl TrialStats {
    fn add(&mut self, tick: i64, hs: &[HerderRow], ts: &[TargetRow]) {
        if self.last.len() < hs.len() {
            self.last.resize(hs.len(), None);
            self.path.resize(hs.len(), 0.0);
            self.order.resize(hs.len(), Vec::new());
        }
        for (i, h) in hs.iter().enumerate() {
            if let Some((x, y)) = self.last[i] {
                self.path[i] += ((h.0 - x).powi(2) + (h.1 - y).powi(2)).sqrt();
            }
            self.last[i] = Some((h.0, h.1));
            if let Some(t) = nearest_within(h.0, h.1, ts, ENGAGEMENT_RADIUS_M)
                && !self.order[i].iter().any(|(o, _)| *o == t)
            {
                self.order[i].push((t, tick));
            }
        }
    }
}

/// The nearest cow within `r` of (x, y), if any (ties: the lower index).
pub fn nearest_within(x: f64, y: f64, ts: &[TargetRow], r: f64) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (j, t) in ts.iter().enumerate() {
        let d2 = (t.0 - x).powi(2) + (t.1 - y).powi(2);
        if d2 < r * r && best.is_none_or(|(_, b)| d2 < b) {
            best = Some((j, d2));
        }
    }
    best.map(|(j, _)| j)
}

/// Policy, model name and hash, parameters (a v2 model's keep-or-switch period among
/// them) of a herder slot from the trial's provenance.
struct HerderInfo {
    kind: String,
    policy: Option<String>,
    model: Option<String>,
    model_sha256: Option<String>,
    parameters: Option<String>,
    /// An AA standing in for a participant lost for good (`on_partner_lost`).
    partner_replaced: bool,
}

fn herder_info(agents: &str) -> Vec<HerderInfo> {
    serde_json::from_str::<Vec<serde_json::Value>>(agents)
        .unwrap_or_default()
        .iter()
        .map(|a| {
            let s = |k: &str| a[k].as_str().map(str::to_string);
            let mut params = serde_json::Map::new();
            for k in ["dpmp", "selection", "plan", "decision_period_s"] {
                if !a[k].is_null() {
                    params.insert(k.into(), a[k].clone());
                }
            }
            HerderInfo {
                kind: s("kind").unwrap_or_else(|| "human".into()),
                policy: s("policy"),
                model: s("model_name"),
                model_sha256: s("model_sha256"),
                parameters: (!params.is_empty()).then(|| serde_json::Value::Object(params).to_string()),
                partner_replaced: a["partner_replaced"].as_bool().unwrap_or(false),
            }
        })
        .collect()
}

/// Unity column prefix of each herder slot: humans `p0, p1, …` then AAs `hA0, …`.
pub fn unity_columns(kinds: &[String]) -> Vec<String> {
    let (mut p, mut a) = (0, 0);
    kinds
        .iter()
        .map(|k| {
            if k == "artificial" {
                a += 1;
                format!("hA{}", a - 1)
            } else {
                p += 1;
                format!("p{}", p - 1)
            }
        })
        .collect()
}

/// Ticks read per query (one message from SQLite's thread, see
/// [`crate::db::export::tick_chunk`]).
const TICK_CHUNK: i64 = 2000;

/// Reads a trial's ticks in order: (tick, recorded time or None, herders, targets).
async fn for_each_tick(
    pool: &Pool,
    trial: i64,
    mut f: impl FnMut(i64, Option<f64>, Vec<HerderRow>, Vec<TargetRow>) -> Result<()>,
) -> Result<u64> {
    let mut n = 0;
    let mut from = i64::MIN;
    loop {
        let rows = crate::db::export::tick_chunk(pool, trial, from, TICK_CHUNK).await?;
        let Some(last) = rows.last().map(|r| r.tick as i64) else { break };
        for r in rows {
            f(r.tick as i64, r.time_s, r.herders, r.targets)?;
            n += 1;
        }
        from = last;
    }
    Ok(n)
}

/// The Unity policy tag of the original human-AA file names.
fn policy_tag(policy: &str) -> String {
    match policy {
        "onnx:hs-drl" => "Model1HumanSensitivePlay".into(),
        "onnx:sp-drl" => "Model1SelfPlay".into(),
        "sca" => "Heuristic".into(),
        p => p.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect(),
    }
}

/// Unity's file-name date and time (`2024228_95318`: no zero padding) of an RFC 3339 time.
fn unity_stamp(at: &str) -> String {
    time::OffsetDateTime::parse(at, &time::format_description::well_known::Rfc3339).map_or_else(
        |_| "0_0".into(),
        |t| format!("{}{}{}_{}{}{}", t.year(), u8::from(t.month()), t.day(), t.hour(), t.minute(), t.second()),
    )
}

/// Player 0 or 1 of a human-AA trial, as the authors' scripts number it: which of the
/// original HumanAA condition files (`…-HumanPlayer1` / `…-HumanPlayer2`, the study's
/// player swap; the human starts where player `p0` / `p1` of the human-human study did)
/// it ran, else the seat.
fn human_player(t: &TrialInfo, seat: usize) -> usize {
    if t.condition_source.contains("HumanPlayer2") {
        1
    } else if t.condition_source.contains("HumanPlayer1") {
        0
    } else {
        seat.min(1)
    }
}

/// The AA folder and session series of the authors' human-AA tree: their scripts take
/// `Session1…` for the heuristic AA (and their earlier ones `Session2…` for the
/// human-sensitive, `Session3…` for the self-play model).
fn aa_series(policy: &str) -> (String, u8) {
    match policy {
        "onnx:hs-drl" => ("Human-Sensitive".into(), 2),
        "onnx:sp-drl" => ("SelfPlay".into(), 3),
        "sca" => ("Heuristic".into(), 1),
        p => (policy_tag(p), 1),
    }
}

/// Where a trial's Unity file goes, relative to the export folder.
fn unity_path(t: &TrialInfo, info: &[HerderInfo], layout: Layout) -> PathBuf {
    // A trial that did not end contained says how it ended (`_timeout`, and with
    // --include-unfinished `_interrupted`, `_running`): a re-import reads it back
    // ([`crate::files::import`]), where the rows alone cannot tell a timeout from a stop.
    let unfinished =
        if matches!(t.outcome.as_str(), "contained" | "not_contained") { String::new() } else { format!("_{}", t.outcome) };
    match layout {
        Layout::Flat => PathBuf::from("unity").join(format!(
            "FirstPersonHerding_session{}__trialIdentifier{:02}_trialOrder{:02}_trial{}{unfinished}.csv",
            t.room_id,
            t.condition_trial_id,
            t.trial_index + 1,
            t.id
        )),
        Layout::Original => {
            let base = format!(
                "FirstPersonHerding_session{}__trialIdentifier{:02}_trialOrder{:02}_{}{unfinished}.csv",
                t.room_id,
                t.condition_trial_id,
                t.trial_index + 1,
                unity_stamp(&t.started_at)
            );
            let humans: Vec<usize> = (0..info.len()).filter(|&i| info[i].kind != "artificial").collect();
            let aa = info.iter().find(|h| h.kind == "artificial").and_then(|h| h.policy.clone());
            let raw = PathBuf::from("RAW_EXPERIMENT_DATA");
            let session = |series: Option<u8>| match series {
                Some(d) => format!("Session{d}{:03}", t.room_id),
                None => format!("Session{}", t.room_id),
            };
            let dir = match (humans.len(), aa) {
                (0, aa) => PathBuf::from("OtherResults")
                    .join("AA-AA_SimulationData")
                    .join(policy_tag(aa.as_deref().unwrap_or("aa")))
                    .join(session(None)),
                (_, Some(aa)) => {
                    let (folder, series) = aa_series(&aa);
                    raw.join("HUMAN-AA_TEAM")
                        .join(folder)
                        .join(format!("HumanPlayer{}", human_player(t, humans[0])))
                        .join(session(Some(series)))
                }
                (1, None) => raw.join("SOLO").join(session(None)),
                (_, None) => raw.join("TWO-HUMAN_HAs").join(session(None)),
            };
            dir.join("ExperimentData").join(base)
        }
    }
}

/// Writes the export bundle for `o` into `out`.
pub async fn export_with(pool: &Pool, o: &ExportOptions, out: &Path) -> Result<ExportReport> {
    let format = o.format.unwrap_or(Format::Tidy);
    let parquet = format == Format::Parquet;
    let mut trials = select(pool, o).await?;
    if format == Format::Unity && !o.include_unfinished {
        trials.retain(TrialInfo::finished);
    }
    std::fs::create_dir_all(out).context(format_args!("cannot create {}", out.display()))?;
    let mut report = ExportReport { trials: trials.len(), ..Default::default() };
    let dt = corral_sim::WorldParams::default().dt;

    let mut herder_ticks = None;
    let mut target_ticks = None;
    let mut jsonl = None;
    match format {
        Format::Tidy | Format::Parquet => {
            let h = Table::create(out, "herder_ticks", parquet)?;
            let t = Table::create(out, "target_ticks", parquet)?;
            report.files.extend([h.file_name(), t.file_name()]);
            (herder_ticks, target_ticks) = (Some(h), Some(t));
        }
        Format::Jsonl => {
            let path = out.join("ticks.jsonl");
            let f = std::fs::File::create(&path).context(format_args!("cannot create {}", path.display()))?;
            jsonl = Some((BufWriter::with_capacity(1 << 20, f), path));
            report.files.push("ticks.jsonl".into());
        }
        Format::Unity => {
            let dir = out.join("unity");
            std::fs::create_dir_all(&dir).context(format_args!("cannot create {}", dir.display()))?
        }
    }
    let mut trials_csv = Table::create(out, "trials", parquet)?;
    let mut herders_csv = Table::create(out, "trial_herders", parquet)?;
    let mut selection_csv = Table::create(out, "selection", parquet)?;
    // Seat holders of the exported rooms.
    let seat_rows = crate::db::export::seat_holders(pool).await?;
    let seated: BTreeMap<(i64, i64), i64> = seat_rows.iter().map(|s| ((s.room_id, s.herder), s.participant_id)).collect();

    let mut n_targets_of: BTreeMap<i64, usize> = BTreeMap::new();
    for t in &trials {
        let info = herder_info(&t.agents);
        let kinds: Vec<String> = info.iter().map(|h| h.kind.clone()).collect();
        let cols = unity_columns(&kinds);
        let mut stats = TrialStats::default();
        let mut n_targets = 0usize;
        let mut unity = None;
        let mut unity_prev: Option<(Vec<HerderRow>, Vec<TargetRow>)> = None;
        let mut unity_header = false;
        let unity_rel = (format == Format::Unity).then(|| unity_path(t, &info, o.layout));
        if let Some(rel) = &unity_rel {
            let path = out.join(rel);
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).context(format_args!("cannot create {}", dir.display()))?;
            }
            let f = std::fs::File::create(&path).context(format_args!("cannot create {}", path.display()))?;
            unity = Some((BufWriter::with_capacity(1 << 18, f), path));
        }
        let n = for_each_tick(pool, t.id, |tick, recorded, hs, ts| {
            let time = recorded.unwrap_or(tick as f64 * dt);
            stats.add(tick, &hs, &ts);
            n_targets = n_targets.max(ts.len());
            if let Some(w) = herder_ticks.as_mut() {
                for (i, h) in hs.iter().enumerate() {
                    w.int(t.id)?
                        .int(tick)?
                        .num(time)?
                        .int(i as i64)?
                        .num(h.0)?
                        .num(h.1)?
                        .num(h.2.to_degrees())?
                        .num(h.3)?
                        .num(h.4)?;
                    w.opt_int(h.5.map(i64::from))?.opt_int(h.6.map(i64::from))?.end()?;
                }
            }
            if let Some(w) = target_ticks.as_mut() {
                for (j, a) in ts.iter().enumerate() {
                    w.int(t.id)?
                        .int(tick)?
                        .num(time)?
                        .int(j as i64)?
                        .num(a.0)?
                        .num(a.1)?
                        .num(a.2)?
                        .num(a.3)?
                        .boolean(a.4)?
                        .end()?;
                }
            }
            if let Some((w, path)) = jsonl.as_mut() {
                let v = serde_json::json!({ "trial_id": t.id, "tick": tick, "time_s": time, "herders": hs, "targets": ts });
                serde_json::to_writer(&mut *w, &v).context(path.display())?;
                writeln!(w).context(path.display())?;
            }
            if let Some((w, path)) = unity.as_mut() {
                if !unity_header {
                    writeln!(w, "{}", crate::files::unity::header(&kinds, ts.len())).context(path.display())?;
                    unity_header = true;
                }
                let prev = unity_prev.as_ref().map(|(h, t)| (h.as_slice(), t.as_slice()));
                let run = crate::files::unity::run_flags(prev, ts.len(), ENGAGEMENT_RADIUS_M);
                writeln!(w, "{}", crate::files::unity::row(&kinds, &hs, &ts, &run, time)).context(path.display())?;
                unity_prev = Some((hs, ts));
            }
            Ok(())
        })
        .await?;
        report.ticks += n;
        if let (Some((mut w, path)), Some(rel)) = (unity, unity_rel) {
            if !unity_header {
                // A trial without ticks still gets a file with its header (its herders; no
                // cow columns, as nothing says how many there were).
                writeln!(w, "{}", crate::files::unity::header(&kinds, 0)).context(path.display())?;
            }
            w.flush().context(path.display())?;
            report.files.push(rel.display().to_string());
        }
        n_targets_of.insert(t.id, n_targets);
        // trials.csv
        let params = serde_json::from_str::<serde_json::Value>(&t.params).ok();
        let profile = params.as_ref().and_then(|v| v["profile"].as_str().map(str::to_string));
        let markers = params.as_ref().and_then(|v| v["display"]["cow_markers"].as_bool()).unwrap_or(false);
        // Trials from before the option drew every cow at its true size.
        let readable = params.as_ref().and_then(|v| v["display"]["readable_cows"].as_bool()).unwrap_or(false);
        let w = &mut trials_csv;
        w.int(t.id)?.int(t.room_id)?.text(&t.room_kind)?.text(&t.purpose)?.opt_int(t.study_id)?.opt_int(t.block_index)?;
        w.opt_text(t.block_name.as_deref())?.opt_text(t.block_kind.as_deref())?.int(t.trial_index)?.text(&t.condition_source)?;
        w.int(t.condition_trial_id)?.int(t.seed)?.opt_num(t.time_limit_s)?.text(&t.outcome)?.opt_text(t.end_reason.as_deref())?;
        w.text(&t.started_at)?.opt_text(t.ended_at.as_deref())?.opt_num(t.duration_s)?.opt_int(t.ticks)?;
        w.int(info.len() as i64)?
            .int(n_targets as i64)?
            .opt_text(profile.as_deref())?
            .boolean(markers)?
            .boolean(readable)?
            .end()?;
        // trial_herders.csv, selection.csv
        for (i, h) in info.iter().enumerate() {
            let w = &mut herders_csv;
            w.int(t.id)?.int(i as i64)?.text(&h.kind)?.text(&cols[i])?.opt_int(seated.get(&(t.room_id, i as i64)).copied())?;
            w.opt_text(h.policy.as_deref())?.opt_text(h.model.as_deref())?.opt_text(h.model_sha256.as_deref())?;
            w.opt_text(h.parameters.as_deref())?.num(stats.path.get(i).copied().unwrap_or(0.0))?;
            w.int(stats.order.get(i).map_or(0, Vec::len) as i64)?.boolean(h.partner_replaced)?.end()?;
            for (k, (target, tick)) in stats.order.get(i).into_iter().flatten().enumerate() {
                selection_csv.int(t.id)?.int(i as i64)?.int(k as i64 + 1)?.int(*target as i64)?.int(*tick)?.end()?;
            }
        }
    }
    if let Some(w) = herder_ticks {
        report.rows += w.finish()?;
    }
    if let Some(w) = target_ticks {
        report.rows += w.finish()?;
    }
    if let Some((mut w, path)) = jsonl {
        w.flush().context(path.display())?;
        report.rows = report.ticks;
    }
    if format == Format::Unity {
        report.rows = report.ticks;
    }
    trials_csv.finish()?;
    herders_csv.finish()?;
    selection_csv.finish()?;
    write_events(pool, &trials, out, parquet).await?;
    report.participants = write_participants(pool, o, &trials, &seat_rows, out, parquet).await?;
    write_attention(pool, &trials, &seated, out, parquet).await?;
    codebook::write(out, &format!("{format:?}").to_lowercase())?;
    let ext = if parquet { "parquet" } else { "csv" };
    for t in ["trials", "trial_herders", "selection", "events", "participants", "participant_trials", "attention"] {
        report.files.push(format!("{t}.{ext}"));
    }
    report.files.extend(["codebook.md", "codebook.json"].map(String::from));
    Ok(report)
}

async fn write_events(pool: &Pool, trials: &[TrialInfo], out: &Path, parquet: bool) -> Result<()> {
    let mut w = Table::create(out, "events", parquet)?;
    let rooms: std::collections::BTreeSet<i64> = trials.iter().map(|t| t.room_id).collect();
    crate::db::export::for_each_event(pool, |e| {
        if rooms.contains(&e.room_id) {
            w.int(e.id)?
                .int(e.room_id)?
                .opt_int(e.trial_id)?
                .opt_int(e.tick)?
                .text(&e.at)?
                .text(&e.kind)?
                .text(&e.data)?
                .end()?;
        }
        Ok(())
    })
    .await?;
    w.finish()?;
    Ok(())
}

/// `attention.csv`: the exported trials' attention reports, with the seat's participant.
async fn write_attention(
    pool: &Pool,
    trials: &[TrialInfo],
    seated: &BTreeMap<(i64, i64), i64>,
    out: &Path,
    parquet: bool,
) -> Result<()> {
    let room_of: BTreeMap<i64, i64> = trials.iter().map(|t| (t.id, t.room_id)).collect();
    let mut w = Table::create(out, "attention", parquet)?;
    crate::db::export::for_each_attention(pool, |a| {
        let Some(room) = room_of.get(&a.trial_id) else { return Ok(()) };
        w.int(a.trial_id)?.int(a.herder)?.opt_int(seated.get(&(*room, a.herder)).copied())?;
        w.num(a.observed_s)?.num(a.hidden_s)?.int(a.hidden_count)?.num(a.blur_s)?.int(a.blur_count)?;
        w.int(a.pointer_lock_lost)?.num(a.longest_idle_s)?.int(a.frames)?.num(a.fps_median)?.num(a.fps_p5)?;
        w.num(a.longest_frame_ms)?.text(&a.keyboard_layout)?.text(&a.flags)?.text(&a.received_at)?.end()?;
        Ok(())
    })
    .await?;
    w.finish()?;
    Ok(())
}

/// `participants.csv` and `participant_trials.csv`: participants who held a seat in an
/// exported room, and with `--study` every participant of the study. Returns how many.
async fn write_participants(
    pool: &Pool,
    o: &ExportOptions,
    trials: &[TrialInfo],
    seats: &[SeatHolder],
    out: &Path,
    parquet: bool,
) -> Result<usize> {
    let rooms: std::collections::BTreeSet<i64> = trials.iter().map(|t| t.room_id).collect();
    let seats: Vec<(i64, i64, i64)> =
        seats.iter().filter(|s| rooms.contains(&s.room_id)).map(|s| (s.room_id, s.herder, s.participant_id)).collect();
    let mut wanted: std::collections::BTreeSet<i64> = seats.iter().map(|s| s.2).collect();
    let all: Vec<ParticipantRow> = crate::db::export::participants(pool).await?;
    if let Some(s) = o.study {
        wanted.extend(all.iter().filter(|p| p.corral_study == Some(s)).map(|p| p.id));
    }
    // AA condition names per study.
    let mut conditions: BTreeMap<i64, Vec<String>> = BTreeMap::new();
    for p in all.iter().filter(|p| wanted.contains(&p.id)) {
        if let Some(s) = p.corral_study
            && !conditions.contains_key(&s)
        {
            let names = crate::db::export::study_file(pool, s)
                .await?
                .and_then(|f| crate::core::studies::StudyFile::parse("study", &f).ok())
                .map(|sf| sf.aa_conditions.iter().map(|c| c.name.clone()).collect())
                .unwrap_or_default();
            conditions.insert(s, names);
        }
    }
    let mut w = Table::create(out, "participants", parquet)?;
    let mut by_id: BTreeMap<i64, (&ParticipantRow, Option<String>, Option<bool>)> = BTreeMap::new();
    for p in all.iter().filter(|p| wanted.contains(&p.id)) {
        let a: serde_json::Value = p.assignment.as_deref().and_then(|a| serde_json::from_str(a).ok()).unwrap_or_default();
        let aa = a["aa_condition"].as_u64().and_then(|i| {
            p.corral_study.and_then(|s| conditions.get(&s)).and_then(|c| c.get(i as usize)).cloned().or(Some(i.to_string()))
        });
        let swap = a["swap"].as_bool();
        let d: serde_json::Value = p.demographics.as_deref().and_then(|d| serde_json::from_str(d).ok()).unwrap_or_default();
        let field = |v: &serde_json::Value| match v {
            serde_json::Value::Null => None,
            serde_json::Value::String(s) => Some(s.clone()),
            other => Some(other.to_string()),
        };
        w.int(p.id)?
            .opt_int(p.corral_study)?
            .opt_int(p.slot_id)?
            .opt_int(p.session_index)?
            .opt_text(aa.as_deref())?
            .opt_bool(swap)?;
        w.text(&p.entry)?
            .opt_text(p.prolific_pid.as_deref())?
            .opt_text(p.study_id.as_deref())?
            .opt_text(p.session_id.as_deref())?;
        w.text(&p.step)?
            .opt_text(p.outcome.as_deref())?
            .opt_text(p.completion_code.as_deref())?
            .opt_text(p.consent_at.as_deref())?;
        let (age, withheld) = age_cells(&d["age"]);
        w.opt_int(age)?.opt_bool(withheld)?.opt_text(field(&d["gender"]).as_deref())?;
        w.opt_text(field(&d["handedness"]).as_deref())?.opt_text(field(&d["gaming"]).as_deref())?;
        w.opt_text(p.comments.as_deref())?.opt_text(p.demographics.as_deref())?.opt_text(p.language.as_deref())?;
        w.text(&p.created_at)?.opt_text(p.ended_at.as_deref())?.end()?;
        by_id.insert(p.id, (p, aa, swap));
    }
    let n = w.finish()? as usize;
    // One row per participant x trial of the exported rooms.
    let mut pt = Table::create(out, "participant_trials", parquet)?;
    for t in trials {
        let info = herder_info(&t.agents);
        for (room, herder, pid) in seats.iter().filter(|s| s.0 == t.room_id) {
            let Some((p, aa, swap)) = by_id.get(pid) else { continue };
            let partner = (0..info.len()).find(|&i| i as i64 != *herder);
            let pinfo = partner.map(|i| &info[i]);
            pt.int(*pid)?.int(t.id)?.int(*room)?.int(*herder)?.opt_int(p.corral_study)?.opt_int(p.session_index)?;
            pt.opt_text(aa.as_deref())?.opt_bool(*swap)?.opt_int(t.block_index)?.opt_text(t.block_kind.as_deref())?;
            pt.int(t.trial_index)?.text(&t.condition_source)?.int(t.condition_trial_id)?;
            pt.opt_int(partner.map(|i| i as i64))?.opt_text(pinfo.map(|h| h.kind.as_str()))?;
            pt.opt_text(pinfo.and_then(|h| h.policy.as_deref()))?.opt_text(pinfo.and_then(|h| h.model_sha256.as_deref()))?;
            let partner_pid = partner.and_then(|i| seats.iter().find(|s| s.0 == t.room_id && s.1 == i as i64)).map(|s| s.2);
            pt.opt_int(partner_pid)?.text(&t.outcome)?.opt_num(t.duration_s)?.end()?;
        }
    }
    pt.finish()?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::age_cells;
    use serde_json::json;

    #[test]
    fn age_is_a_number_and_a_withheld_age_a_blank_with_its_flag() {
        assert_eq!(age_cells(&json!(30)), (Some(30), Some(false)));
        assert_eq!(age_cells(&json!(30.0)), (Some(30), Some(false)));
        assert_eq!(age_cells(&json!("prefer not to say")), (None, Some(true)));
        assert_eq!(age_cells(&serde_json::Value::Null), (None, None));
    }
}
