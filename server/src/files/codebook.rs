//! The export's schema: every table, its columns, their types, units and allowed values.
//! The export writes its headers from here and `codebook.md` / `codebook.json` with it,
//! so the files and their description cannot drift apart.
//!
//! Types (fixed whatever the data; `?` = may be empty):
//! `int` (64-bit integer), `float` (shortest decimal that reads back exactly), `bool`
//! (`true` / `false`), `string`, `timestamp` (RFC 3339, UTC), `json` (a JSON text).
//! The tick tables' numbers are at the log's precision: positions to 1 mm, headings to
//! 0.001 rad, velocities to 1 mm/s (the server stores ticks in fixed point,
//! `db/store/chunk.rs`); recorded times of imports exactly.
//! `codebook.json` gives each column's pandas dtype too (`Int64` for a nullable int,
//! `boolean` for a nullable bool), so `pd.read_csv(f, dtype=...)` reads every file alike.

use std::path::Path;

/// Version of the export layout.
pub const SCHEMA_VERSION: &str = "corral-export/2";

/// One column of an exported table.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Column {
    pub name: &'static str,
    /// See the module docs.
    #[serde(rename = "type")]
    pub ty: &'static str,
    pub unit: &'static str,
    /// Allowed values, when the column is a category.
    pub values: &'static [&'static str],
    pub meaning: &'static str,
}

const fn c(name: &'static str, ty: &'static str, unit: &'static str, meaning: &'static str) -> Column {
    Column { name, ty, unit, values: &[], meaning }
}

const fn e(name: &'static str, ty: &'static str, values: &'static [&'static str], meaning: &'static str) -> Column {
    Column { name, ty, unit: "", values, meaning }
}

/// Outcomes of a trial.
pub const OUTCOMES: &[&str] = &["running", "contained", "timeout", "interrupted", "not_contained"];
/// What a room was for.
pub const PURPOSES: &[&str] = &["public", "admin", "demo", "study", "demo-flow", "imported"];
/// Event kinds the server logs.
pub const EVENT_KINDS: &[&str] = &[
    "room_opened",
    "room_finished",
    "trial_started",
    "trial_ended",
    "trial_interrupted",
    "engagement_started",
    "engagement_ended",
    "contained",
    "escaped",
    "target_changed",
    "selector_failed",
    "fallback_started",
    "fallback_ended",
    "seat_connected",
    "seat_disconnected",
    "seat_reconnected",
    "seat_replaced",
    "partner_replaced",
    "paused",
    "resumed",
    "tab_hidden",
    "tab_visible",
    "stall",
    "admin_message",
    "admin_ended",
];

/// The tables, in the order the codebook lists them: (file stem, what one row is, columns).
pub const TABLES: &[(&str, &str, &[Column])] = &[
    (
        "trials",
        "one trial",
        &[
            c("trial_id", "int", "", "the trial (stable id; joins every other table)"),
            c("room_id", "int", "", "the room it ran in"),
            e("room_kind", "string", &["solo", "aa", "human-human", "human-aa", "aa-aa", "imported"], "who herds"),
            e("room_purpose", "string", PURPOSES, "what the room was for (demo rooms are left out unless --include-demo)"),
            c("study_id", "int?", "", "Corral's study (participant rooms)"),
            c("block_index", "int?", "", "index of the study block (0-based, in the study file)"),
            c("block_name", "string?", "", "its name in the study file"),
            e("block_kind", "string?", &["practice", "test"], "practice or test block"),
            c("trial_index", "int", "", "position in the room's run, 0-based"),
            c("condition_source", "string", "", "condition file (or the imported file's name)"),
            c("condition_trial_id", "int", "", "trial_id in that file"),
            c("seed", "int", "", "seed of the trial's random draws"),
            c("time_limit_s", "float?", "s", "time limit; empty when not known (imports)"),
            e("outcome", "string", OUTCOMES, "how it ended (not_contained: an import whose last row is not all contained)"),
            c("end_reason", "string?", "", "why it ended early (interrupted: shutdown, server_crash, grace_expired, ...)"),
            c("started_at", "timestamp", "", "when it started (UTC)"),
            c("ended_at", "timestamp?", "", "when it ended (UTC)"),
            c(
                "duration_s",
                "float?",
                "s",
                "simulated time from start to end (a trial interrupted by a crash: to its last logged tick)",
            ),
            c("ticks", "int?", "", "last tick stepped"),
            c("n_herders", "int", "", "herder slots"),
            c("n_targets", "int", "", "cows"),
            e("profile", "string?", &["thesis", "improved"], "the model's rule set (docs/model.md); empty before profiles"),
            c(
                "cow_markers",
                "bool",
                "",
                "the participants' screens marked the cows out of view (a block's cow_markers; false: the thesis' view)",
            ),
            c(
                "readable_cows",
                "bool",
                "",
                "far cows were drawn larger, at least 1/30 of the view's height (up to 3x, from about 34 m; a block's readable_cows, default true); false: every cow at its true size, as the thesis",
            ),
        ],
    ),
    (
        "trial_herders",
        "one herder slot of a trial",
        &[
            c("trial_id", "int", "", "the trial"),
            c("herder", "int", "", "herder slot (h0, h1 in the tick tables; the seat)"),
            e("kind", "string", &["human", "artificial"], "who controls it"),
            c("unity_column", "string", "", "its column prefix in the Unity layout (humans p0.., then AAs hA0..)"),
            c("participant_id", "int?", "", "the participant in the seat (participant rooms)"),
            c("policy", "string?", "", "AA target selection: sca, scd, sa, sd, dcz, plan, onnx:NAME"),
            c("model_name", "string?", "", "learned policy: the model card's name"),
            c("model_sha256", "string?", "", "learned policy: SHA-256 of the ONNX file"),
            c("parameters", "json?", "", "AA: DPMP, selection (and planner) parameters; a v2 model's decision_period_s"),
            c("path_length_m", "float", "m", "distance travelled"),
            c("n_engaged", "int", "", "cows it engaged (rows in selection.csv)"),
            c(
                "partner_replaced",
                "bool",
                "",
                "an AA in the seat of a participant who did not come back within the grace window (a block's on_partner_lost; events: partner_replaced)",
            ),
        ],
    ),
    (
        "selection",
        "a cow a herder engaged, in order",
        &[
            c("trial_id", "int", "", "the trial"),
            c("herder", "int", "", "herder slot"),
            c("order", "int", "", "1 = the first cow it engaged"),
            c("target", "int", "", "the cow (t0.. in the tick tables)"),
            c(
                "tick",
                "int",
                "",
                "first tick it was the herder's engaged cow: the nearest cow within 10 m (the thesis' analyses' rule)",
            ),
        ],
    ),
    (
        "herder_ticks",
        "a herder at a tick (tidy format)",
        &[
            c("trial_id", "int", "", "the trial"),
            c("tick", "int", "", "tick, 0 = start state; 50 per second"),
            c("time_s", "float", "s", "tick x 0.02 (imports: the recording's own time)"),
            c("herder", "int", "", "herder slot"),
            c("x", "float", "m", "position, to 1 mm"),
            c("y", "float", "m", "position (Unity z), to 1 mm"),
            c("heading_deg", "float", "deg", "yaw (Unity: from +y, clockwise), logged to 0.001 rad"),
            c("vx", "float", "m/s", "velocity, to 1 mm/s"),
            c("vy", "float", "m/s", "velocity, to 1 mm/s"),
            c("keys", "int?", "", "held keys of a human: W=1, A=2, S=4, D=8; empty for an AA"),
            c("target", "int?", "", "an AA's current target cow; empty when none or human"),
        ],
    ),
    (
        "target_ticks",
        "a cow at a tick (tidy format)",
        &[
            c("trial_id", "int", "", "the trial"),
            c("tick", "int", "", "tick"),
            c("time_s", "float", "s", "as in herder_ticks"),
            c("target", "int", "", "the cow"),
            c("x", "float", "m", "position, to 1 mm"),
            c("y", "float", "m", "position (Unity z), to 1 mm"),
            c("vx", "float", "m/s", "velocity, to 1 mm/s"),
            c("vy", "float", "m/s", "velocity, to 1 mm/s"),
            c("contained", "bool", "", "in the containment zone and at rest"),
        ],
    ),
    (
        "events",
        "something that happened in a room",
        &[
            c("event_id", "int", "", "order of logging"),
            c("room_id", "int", "", "the room"),
            c("trial_id", "int?", "", "the trial, if during one"),
            c("tick", "int?", "", "tick, if during a trial"),
            c("at", "timestamp", "", "when (UTC)"),
            e("kind", "string", EVENT_KINDS, "what"),
            c("data", "json", "", "its details"),
        ],
    ),
    (
        "participants",
        "a participant",
        &[
            c("participant_id", "int", "", "the participant (stable id)"),
            c("corral_study_id", "int?", "", "Corral's study (trials.study_id)"),
            c("slot_id", "int?", "", "the scheduled slot they joined"),
            c("session_index", "int?", "", "session number in the study's balanced design, 0-based"),
            c("aa_condition", "string?", "", "between-subjects AA condition (its name in the study file)"),
            c("player_swap", "bool?", "", "player 1 and 2 starting positions swapped"),
            e("entry", "string", &["link", "prolific"], "how they arrived"),
            c("prolific_pid", "string?", "", "Prolific's PROLIFIC_PID"),
            c("prolific_study_id", "string?", "", "Prolific's STUDY_ID"),
            c("prolific_session_id", "string?", "", "Prolific's SESSION_ID"),
            c("step", "string", "", "where they are (or stopped) in the flow"),
            c(
                "outcome",
                "string?",
                "",
                "how their session ended: completed, declined, no_partner, partner_lost, disconnected, interrupted (docs/studies.md)",
            ),
            c("completion_code", "string?", "", "the code they were given"),
            c("consent_at", "timestamp?", "", "when they consented"),
            c("age", "int?", "years", "as answered; empty when not answered or withheld"),
            c("age_withheld", "bool?", "", "true: \"prefer not to say\"; empty when the questionnaire was not answered"),
            c("gender", "string?", "", "as answered"),
            c("handedness", "string?", "", "as answered"),
            c("gaming", "string?", "", "video-game frequency, as answered"),
            c("comments", "string?", "", "debrief comments"),
            c("answers", "json?", "", "every questionnaire answer by question id (the study's extra questions too)"),
            c("language", "string?", "", "the language they took the study in"),
            c("created_at", "timestamp", "", "arrival (UTC)"),
            c("ended_at", "timestamp?", "", "when their session ended (UTC)"),
        ],
    ),
    (
        "participant_trials",
        "a participant in a trial",
        &[
            c("participant_id", "int", "", "the participant"),
            c("trial_id", "int", "", "the trial"),
            c("room_id", "int", "", "its room"),
            c("herder", "int", "", "their herder slot (seat)"),
            c("study_id", "int?", "", "Corral's study"),
            c("session_index", "int?", "", "their session number"),
            c("aa_condition", "string?", "", "their AA condition"),
            c("player_swap", "bool?", "", "player 1/2 swapped"),
            c("block_index", "int?", "", "study block"),
            e("block_kind", "string?", &["practice", "test"], "practice or test"),
            c("trial_index", "int", "", "position in the room's run"),
            c("condition_source", "string", "", "condition file"),
            c("condition_trial_id", "int", "", "trial_id in it"),
            c("partner_herder", "int?", "", "the other herder slot, if any"),
            e("partner_kind", "string?", &["human", "artificial"], "who the partner was"),
            c("partner_policy", "string?", "", "the AA partner's policy"),
            c("partner_model_sha256", "string?", "", "the AA partner's model hash (learned policies)"),
            c("partner_participant_id", "int?", "", "the human partner"),
            e("outcome", "string", OUTCOMES, "the trial's outcome"),
            c("duration_s", "float?", "s", "the trial's duration"),
        ],
    ),
    (
        "attention",
        "what a participant's page measured of their attention during one trial (sent after the trial; none when the page was closed before its end)",
        &[
            c("trial_id", "int", "", "the trial"),
            c("herder", "int", "", "the participant's herder slot (seat)"),
            c("participant_id", "int?", "", "the participant in the seat (participant rooms)"),
            c(
                "observed_s",
                "float",
                "s",
                "how long the page watched the trial run, pauses included (less after a reload mid-trial)",
            ),
            c("hidden_s", "float", "s", "time with the tab hidden (another tab, a minimised window)"),
            c("hidden_count", "int", "", "times the tab was hidden"),
            c("blur_s", "float", "s", "time with the window out of focus"),
            c("blur_count", "int", "", "times the window lost focus"),
            c("pointer_lock_lost", "int", "", "times mouse look (pointer lock) was lost while the trial ran"),
            c("longest_idle_s", "float", "s", "the longest stretch without key or mouse input"),
            c("frames", "int", "", "frames drawn"),
            c("fps_median", "float", "1/s", "median frame rate"),
            c("fps_p5", "float", "1/s", "5th percentile of the frame rate (its slowest 5 % of frames)"),
            c("longest_frame_ms", "float", "ms", "the longest frame"),
            c(
                "keyboard_layout",
                "string",
                "",
                "the layout the movement keys were read on (qwerty, azerty, qwertz, ... or unknown)",
            ),
            c(
                "flags",
                "string",
                "",
                "the study's [attention] thresholds it went over, comma-separated (hidden, blur, idle, pointer_lock, fps); empty: none",
            ),
            c("received_at", "timestamp", "", "when the server stored it (UTC)"),
        ],
    ),
];

/// The columns of `table` (empty for an unknown name).
pub fn columns(table: &str) -> &'static [Column] {
    TABLES.iter().find(|t| t.0 == table).map_or(&[], |t| t.2)
}

/// The pandas dtype of a column type.
pub fn pandas_dtype(ty: &str) -> &'static str {
    match ty {
        "int" => "int64",
        "int?" => "Int64",
        "float" | "float?" => "float64",
        "bool" | "bool?" => "boolean",
        _ => "string",
    }
}

/// Writes `codebook.md` and `codebook.json` into `out`.
pub fn write(out: &Path, format: &str) -> crate::Result<()> {
    use crate::error::Context;
    let mut md = format!(
        "# Corral export codebook\n\nSchema `{SCHEMA_VERSION}` · tick format `{format}` · written {}\n\n\
Units: metres on the plane (x, y; Unity's z is y), seconds, degrees, m/s. Ticks are 0.02 s (50 Hz); tick 0 is the start\n\
state. Types are fixed whatever the data: `int`, `float`, `bool` (`true`/`false`), `string`, `timestamp` (RFC 3339 UTC),\n\
`json`; `?` = may be empty. `codebook.json` has the same with pandas dtypes (Parquet files carry them in their `pandas`\n\
metadata, so a plain `pd.read_parquet` gives them). Every table joins on `trial_id`,\n\
`room_id`, `participant_id` (stable ids kept in the database for ever).\n\n",
        crate::db::store::now_iso()
    );
    let mut tables = serde_json::Map::new();
    for (name, row, cols) in TABLES {
        if (*name == "herder_ticks" || *name == "target_ticks") && format != "tidy" && format != "parquet" {
            continue;
        }
        let ext = if format == "parquet" { "parquet" } else { "csv" };
        md.push_str(&format!(
            "## {name}.{ext}\nOne row = {row}.\n\n| column | type | unit | values | meaning |\n|---|---|---|---|---|\n"
        ));
        let mut jcols = Vec::new();
        for col in *cols {
            md.push_str(&format!("| {} | {} | {} | {} | {} |\n", col.name, col.ty, col.unit, col.values.join(", "), col.meaning));
            let mut v = serde_json::to_value(col).context("codebook.json")?;
            v["pandas_dtype"] = serde_json::json!(pandas_dtype(col.ty));
            jcols.push(v);
        }
        md.push('\n');
        tables.insert(format!("{name}.{ext}"), serde_json::json!({ "row": row, "columns": jcols }));
    }
    // The sections of the tick files this export wrote, and no other.
    if format == "jsonl" {
        md.push_str(
            "## ticks.jsonl\nOne object per tick: `trial_id`, `tick`, `time_s`, `herders` [[x, y, heading_rad, vx, vy, keys, target]],\n\
`targets` [[x, y, vx, vy, contained]]; numbers at the log's precision (1 mm, 0.001 rad, 1 mm/s).\n\n",
        );
    }
    if format == "unity" {
        md.push_str(
            "## unity/\nThe original FirstPersonHerding layout, one file per finished trial, named `…_timeout.csv` when it timed out\n\
(`--include-unfinished`: also the others, `…_{outcome}.csv`; `corral import` reads the outcome back from the name): `p*` = human players, then `hA*` = artificial herders (`trial_herders.csv` maps each to its slot): x, y\n\
(height 1), z, rotation quaternion xq..wq (a yaw a is (0, sin a/2, 0, cos a/2)); `t*` = cows: position (height 0.5), rotation\n\
(the identity: Unity's cows were rigid bodies that rolled and turned; Corral does not model it), velocity xv, yv (0), zv, `ct` = contained, `run` = a herder was\n\
within the 10 m influence distance in the previous row (as Unity computed it); `cZxpos, cZy, cZz` = the zone; `time`, s.\n\
`--layout original`: the folders the authors' analysis scripts read, `RAW_EXPERIMENT_DATA/HUMAN-AA_TEAM/{AA}/HumanPlayer{0|1}/Session{1|2|3}{room}/ExperimentData/`\n\
for human-AA (0|1: the HumanAA condition file played, `…-HumanPlayer1|2`, i.e. the player swap, numbered as their scripts number it; AA: Heuristic,\n\
Human-Sensitive, SelfPlay, or the policy; the session's first digit 1|2|3 the same), `RAW_EXPERIMENT_DATA/TWO-HUMAN_HAs/Session{room}/ExperimentData/`,\n\
`RAW_EXPERIMENT_DATA/SOLO/Session{room}/ExperimentData/`, and `OtherResults/AA-AA_SimulationData/{AA}/Session{room}/ExperimentData/` for AA-AA.\n",
        );
    }
    let path = out.join("codebook.md");
    std::fs::write(&path, md).context(format_args!("cannot write {}", path.display()))?;
    let json = serde_json::json!({ "schema": SCHEMA_VERSION, "format": format, "tables": tables });
    let path = out.join("codebook.json");
    let text = serde_json::to_string_pretty(&json).context("codebook.json")?;
    std::fs::write(&path, text).context(format_args!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The codebook describes the files its export wrote: the tick sections of its format
    /// only.
    #[test]
    fn each_format_describes_its_own_tick_files() {
        for (format, has, hasnt) in [
            ("tidy", vec!["## herder_ticks.csv", "## target_ticks.csv"], vec!["ticks.jsonl", "## unity/", ".parquet"]),
            ("parquet", vec!["## herder_ticks.parquet", "## trials.parquet"], vec!["ticks.jsonl", "## unity/", ".csv\n"]),
            ("jsonl", vec!["## ticks.jsonl", "## trials.csv"], vec!["herder_ticks", "## unity/"]),
            ("unity", vec!["## unity/", "## trials.csv"], vec!["herder_ticks", "ticks.jsonl"]),
        ] {
            let dir = tempfile::tempdir().unwrap();
            write(dir.path(), format).unwrap();
            let md = std::fs::read_to_string(dir.path().join("codebook.md")).unwrap();
            for h in has {
                assert!(md.contains(h), "{format}: {h}");
            }
            for h in hasnt {
                assert!(!md.contains(h), "{format}: not {h}");
            }
        }
    }

    /// The first string literal after each `marker` in `src`.
    fn literals_after<'a>(src: &'a str, marker: &str) -> Vec<&'a str> {
        src.match_indices(marker)
            .filter_map(|(i, _)| {
                let rest = &src[i + marker.len()..];
                let start = rest.find('"')? + 1;
                // Only a literal within the call's first line or two, not a later argument.
                if rest[..start].contains(';') {
                    return None;
                }
                let end = start + rest[start..].find('"')?;
                Some(&rest[start..end])
            })
            .collect()
    }

    #[test]
    fn every_event_kind_the_server_logs_is_in_the_codebook() {
        let room = include_str!("../runtime/room.rs");
        let mut kinds: Vec<&str> = literals_after(room, "self.event(");
        // World events mapped to their names: `Event::X { .. } => ("name", ...)`.
        for (i, _) in room.match_indices("=> (\"") {
            let rest = &room[i + 5..];
            kinds.push(&rest[..rest.find('"').unwrap()]);
        }
        kinds.sort();
        kinds.dedup();
        assert!(kinds.len() >= 12, "the scan finds the server's events: {kinds:?}");
        for k in kinds {
            assert!(EVENT_KINDS.contains(&k), "event `{k}` (room.rs) is not in codebook::EVENT_KINDS");
        }
    }

    #[test]
    fn every_trial_outcome_is_in_the_codebook() {
        use corral_protocol::TrialOutcome::*;
        for o in [Contained, Timeout, Interrupted] {
            let name = serde_json::to_value(o).unwrap();
            assert!(OUTCOMES.contains(&name.as_str().unwrap()), "{name}");
        }
        assert!(OUTCOMES.contains(&"running") && OUTCOMES.contains(&"not_contained"));
    }

    #[test]
    fn every_table_has_distinct_typed_columns() {
        let types =
            ["int", "int?", "float", "float?", "bool", "bool?", "string", "string?", "timestamp", "timestamp?", "json", "json?"];
        for (name, _, cols) in TABLES {
            let mut names: Vec<&str> = cols.iter().map(|c| c.name).collect();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), cols.len(), "{name}: a column twice");
            for c in *cols {
                assert!(types.contains(&c.ty), "{name}.{}: unknown type {}", c.name, c.ty);
            }
        }
    }
}
