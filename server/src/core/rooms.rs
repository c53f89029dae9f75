//! Room kinds and requests → specs: what a room runs (condition file, trials, seats and
//! their policies, timings, the study block), validated from what a caller may name.

use crate::core::conditions;
use crate::core::policies::Policy;
use crate::core::trials::parse_trial_list_max;
use corral_sim::{ConditionSet, WorldParams, parse_conditions};
use serde::{Deserialize, Serialize};

/// How one herder slot is filled.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SeatKind {
    /// A participant connects with a token.
    Human,
    /// The server runs an AA with this policy.
    Artificial { policy: Policy },
}

/// The block of a study a participant room runs (recorded with the room).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct BlockInfo {
    /// Index of the block in the study file (or the demo flow's: 0 practice, 1 trials).
    pub index: u32,
    /// Its name in the study file.
    pub name: String,
    /// `practice` or `test`.
    pub kind: String,
}

/// Everything a room runs, resolved and validated.
#[derive(Clone, Debug, Serialize)]
pub struct RoomSpec {
    /// `solo`, `aa`, `human-human`, `human-aa`, `aa-aa`.
    pub kind: String,
    /// The condition file.
    #[serde(skip)]
    pub conditions: ConditionSet,
    /// Its name.
    pub conditions_source: String,
    /// Condition `trial_id`s in the order they are run.
    pub trials: Vec<u32>,
    /// Per herder slot.
    pub seats: Vec<SeatKind>,
    /// Overrides the files' `trial_length`, s.
    pub time_limit_s: Option<f64>,
    /// Countdown before each trial, s.
    pub countdown_s: f64,
    /// Break between trials, s.
    pub inter_trial_s: f64,
    /// How long an empty human seat is waited for, s.
    pub grace_s: f64,
    /// Seed of trial `i` is `seed + i`.
    pub seed: u64,
    /// Start again from the first trial after the last (demo and load rooms).
    pub repeat: bool,
    /// A longer break after every this many trials (0 = none).
    pub break_every: u32,
    /// Length of that break, s.
    pub break_s: f64,
    /// The study the room runs for (participant rooms).
    pub study_id: Option<i64>,
    /// The study block it runs (participant rooms).
    pub block: Option<BlockInfo>,
    /// Per herder slot: the participant who holds it (study and flow rooms); set when the
    /// room opens, kept out of the logged spec (the seats' rows say it).
    #[serde(skip)]
    pub participants: Vec<Option<i64>>,
    /// What the room is for: `public` (the anonymous API), `admin`, `demo` (the
    /// always-on demo room), `study` (a study's participant room), `demo-flow` (the
    /// built-in participant flow). Exports leave `demo` rooms out unless asked.
    pub purpose: String,
    /// The rules and parameters every trial runs with (recorded in each trial row).
    pub model: corral_sim::ModelParams,
    /// A lobby that does not fill ends after this long, s (`lobby_timeout`).
    pub lobby_timeout_s: f64,
    /// A room nobody is connected to (no seat, no spectator) ends after this long, s
    /// (`abandoned`); None = never (admin rooms, the demo room).
    pub unwatched_end_s: Option<f64>,
    /// Whether its trials go into the log (trial rows, every tick, their events). Every
    /// room but the always-on demo room (which `corral serve --log-demo` logs too): left
    /// running it would write ~185 MB an hour that no study owns.
    pub log_trials: bool,
    /// The AA that takes over a human seat whose participant did not come back within the
    /// grace window, while another participant stays ([`RoomRequest::on_partner_lost`]);
    /// None: the room ends (`grace_expired`).
    pub on_partner_lost: Option<Policy>,
    /// Its AA seats stand in for a participant lost in an earlier block
    /// ([`RoomRequest::partner_replaced`]).
    pub partner_replaced: bool,
    /// A hidden tab pauses the room as an empty seat does ([`RoomRequest::pause_when_hidden`]).
    pub pause_when_hidden: bool,
    /// Participants' screens mark the cows out of view ([`RoomRequest::cow_markers`]).
    pub cow_markers: bool,
    /// Far cows are drawn larger, to stay readable ([`RoomRequest::readable_cows`]).
    pub readable_cows: bool,
    /// The thresholds that flag a seat's attention report (the study's; defaults elsewhere).
    pub attention: crate::core::attention::AttentionLimits,
}

/// A request to open a room without a study (demos, tests, load runs).
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RoomRequest {
    /// `solo`, `aa`, `human-human`, `human-aa` or `aa-aa`.
    pub kind: String,
    /// AA policy: one for every AA seat, or a comma-separated list (default `sca`).
    pub policy: Option<String>,
    /// An embedded condition file (`iniExperimentC`, ...); the default depends on `kind`.
    pub conditions: Option<String>,
    /// Or a whole condition file in the original format.
    pub conditions_csv: Option<String>,
    /// Trials to run, by `trial_id`: `1,4-6` (default: all).
    pub trials: Option<String>,
    /// Overrides the files' time limit, s.
    pub time_limit_s: Option<f64>,
    /// Countdown before each trial, s (default 3).
    pub countdown_s: Option<f64>,
    /// Break between trials, s (default 3).
    pub inter_trial_s: Option<f64>,
    /// Grace window for an empty human seat, s (default: the server's).
    pub grace_s: Option<f64>,
    /// Seed of the first trial (default 0).
    pub seed: Option<u64>,
    /// Start over after the last trial (default false).
    pub repeat: Option<bool>,
    /// A longer break after every this many trials (default: none).
    pub break_every: Option<u32>,
    /// Its length, s (default 30).
    pub break_s: Option<f64>,
    /// The model's rules: `thesis` (default) or `improved`.
    pub profile: Option<String>,
    /// Parameter overrides `{"dpmp.k_g": 40, "selection.release_settling": true}`; they
    /// win over a condition file's own DPMP columns.
    pub parameters: Option<std::collections::BTreeMap<String, serde_json::Value>>,
    /// What happens when a participant does not come back within the grace window:
    /// `end` (default: the room ends, `grace_expired`) or an AA policy (`sca`, `plan`,
    /// `onnx:NAME`) that takes the lost seat over for the rest of the room's trials, so
    /// the participant who stayed finishes them (the trials say `partner_replaced`).
    pub on_partner_lost: Option<String>,
    /// The participant's partner was lost for good in an earlier block and an AA goes on in
    /// their place (its trials say `partner_replaced`): set by the flow, never from a body.
    #[serde(skip)]
    pub partner_replaced: bool,
    /// Pause while a participant's tab is hidden, as for an empty seat (default false).
    pub pause_when_hidden: Option<bool>,
    /// Mark the cows out of view at the edge of participants' screens (default false: the
    /// thesis showed none).
    pub cow_markers: Option<bool>,
    /// Draw far cows larger so they stay readable (at least 1/30 of the view's height, up
    /// to 3x; default true); false: every cow at its true size, as the thesis.
    pub readable_cows: Option<bool>,
    /// The study's attention thresholds: set by the flow, never from a request body.
    #[serde(skip)]
    pub attention: Option<crate::core::attention::AttentionLimits>,
    /// The study block a participant room runs: set by the flow, never from a request body.
    #[serde(skip)]
    pub block: Option<BlockInfo>,
}

fn in_range(name: &str, v: Option<f64>, default: f64, lo: f64, hi: f64) -> Result<f64, String> {
    let v = v.unwrap_or(default);
    if !(v.is_finite() && v >= lo && v <= hi) {
        return Err(format!("{name} must be between {lo} and {hi}"));
    }
    Ok(v)
}

/// Who asks for a room, and so what it may name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Caller {
    /// The anonymous `POST /api/rooms`: shipped condition files, heuristics and shipped
    /// models only.
    Anonymous,
    /// The anonymous API on a lab server (`--custom-rooms`): condition files sent with
    /// the request too. Never a model file.
    AnonymousCustom,
    /// An admin, a study, the server's own flow or demo: anything, model files included
    /// (which may read a file: call from a blocking thread).
    Trusted,
}

/// The server-wide defaults a room request is resolved with.
#[derive(Clone, Copy, Debug)]
pub struct RoomDefaults {
    /// Grace window for an empty human seat, s.
    pub grace_s: f64,
    /// A lobby nobody joins (and, for anonymous rooms, a room nobody watches) ends after
    /// this long, s.
    pub idle_s: f64,
}

/// A request's trials as a participant is told of them before the room opens: how many,
/// and the longest a trial may take (s). None when its conditions are not named or are
/// not valid (the room itself would say why).
pub fn outline(req: &RoomRequest) -> Option<(usize, f64)> {
    let params = WorldParams::default();
    let set = match (&req.conditions_csv, &req.conditions) {
        (Some(csv), _) => parse_conditions("conditions.csv", csv, &params).ok()?,
        (None, Some(name)) => conditions::embedded(name, &params)?,
        (None, None) => return None,
    };
    let ids = match &req.trials {
        Some(t) => parse_trial_list_max(t, crate::core::limits::MAX_TRIALS_PER_ROOM).ok()?,
        None => set.trials.iter().map(|t| t.trial_id).collect(),
    };
    let longest =
        ids.iter().filter_map(|id| set.trial(*id)).map(|t| req.time_limit_s.unwrap_or(t.trial_length_s)).fold(0.0, f64::max);
    Some((ids.len(), longest))
}

/// Validates a room request into a spec. Errors say what to change. Every list and
/// file is bounded before it is expanded or parsed.
pub fn resolve(req: RoomRequest, defaults: RoomDefaults, caller: Caller) -> Result<RoomSpec, String> {
    use crate::core::limits::*;
    let (n_aa_default, seats_kind, default_file): (usize, &[bool], &str) = match req.kind.as_str() {
        "solo" => (0, &[true], "iniExperimentA"),
        "aa" => (1, &[false], "iniExperimentA"),
        "human-human" => (0, &[true, true], "iniExperimentC"),
        "human-aa" => (1, &[true, false], "iniExperimentC-HumanAA-HumanPlayer1"),
        "aa-aa" => (2, &[false, false], "iniExperimentC"),
        other => return Err(format!("unknown room kind `{}`: expected solo, aa, human-human, human-aa or aa-aa", shown(other))),
    };
    let params = WorldParams::default();
    let conditions = match (&req.conditions_csv, &req.conditions) {
        (Some(_), Some(_)) => return Err("give conditions or conditions_csv, not both".into()),
        (Some(_), None) if caller == Caller::Anonymous => {
            return Err(
                "conditions_csv is for admins here (POST /api/admin/rooms); name a shipped condition file with `conditions`"
                    .into(),
            );
        }
        (Some(csv), None) => {
            if csv.len() > MAX_CONDITIONS_CSV_BYTES {
                return Err(format!("conditions_csv has {} bytes; the limit is {MAX_CONDITIONS_CSV_BYTES}", csv.len()));
            }
            let rows = csv.lines().filter(|l| !l.trim().is_empty()).count().saturating_sub(1);
            if rows > MAX_CONDITION_ROWS {
                return Err(format!("conditions_csv has {rows} trials; the limit is {MAX_CONDITION_ROWS}"));
            }
            let c = parse_conditions("conditions.csv", csv, &params).map_err(|e| e.to_string())?;
            if let Some(t) = c.trials.iter().find(|t| t.targets.len() > MAX_TARGETS_PER_TRIAL) {
                return Err(format!(
                    "trial {} of conditions.csv has {} targets; the limit is {MAX_TARGETS_PER_TRIAL}",
                    t.trial_id,
                    t.targets.len()
                ));
            }
            c
        }
        (None, name) => {
            let name = name.as_deref().unwrap_or(default_file);
            conditions::embedded(name, &params).ok_or_else(|| {
                let known: Vec<&str> = conditions::EMBEDDED.iter().map(|(n, _)| *n).collect();
                format!("unknown condition file `{}`; embedded: {}", shown(name), known.join(", "))
            })?
        }
    };
    let trials = match &req.trials {
        Some(t) => parse_trial_list_max(t, MAX_TRIALS_PER_ROOM)?,
        None => conditions.trials.iter().map(|t| t.trial_id).take(MAX_TRIALS_PER_ROOM).collect(),
    };
    for id in &trials {
        let t = conditions.trial(*id).ok_or_else(|| format!("{} has no trial {id}", conditions.source))?;
        if t.herders.len() != seats_kind.len() {
            return Err(format!(
                "trial {id} of {} has {} herder slots but a {} room has {}",
                conditions.source,
                t.herders.len(),
                req.kind,
                seats_kind.len()
            ));
        }
    }
    let policy = req.policy.as_deref().unwrap_or("sca");
    if policy.len() > MAX_NAME_CHARS {
        return Err(format!("policy has {} characters; the limit is {MAX_NAME_CHARS}", policy.len()));
    }
    let names: Vec<String> = policy.split(',').map(|s| s.trim().to_string()).collect();
    if names.len() != 1 && names.len() != n_aa_default {
        return Err(format!("policy lists {} policies but the room has {n_aa_default} AA seats", names.len()));
    }
    let mut aa_i = 0;
    let mut seats = Vec::new();
    for &human in seats_kind {
        if human {
            seats.push(SeatKind::Human);
        } else {
            let name = &names[if names.len() == 1 { 0 } else { aa_i }];
            let policy = match caller {
                Caller::Trusted => crate::core::policies::Policy::resolve(name)?,
                Caller::Anonymous | Caller::AnonymousCustom => crate::core::policies::Policy::resolve_shipped(name)?,
            };
            seats.push(SeatKind::Artificial { policy });
            aa_i += 1;
        }
    }
    let resolve = |name: &str| match caller {
        Caller::Trusted => crate::core::policies::Policy::resolve(name),
        Caller::Anonymous | Caller::AnonymousCustom => crate::core::policies::Policy::resolve_shipped(name),
    };
    let on_partner_lost = match req.on_partner_lost.as_deref().map(str::trim) {
        None | Some("end") => None,
        Some(name) if name.len() > MAX_NAME_CHARS => {
            return Err(format!("on_partner_lost has {} characters; the limit is {MAX_NAME_CHARS}", name.len()));
        }
        Some(name) => Some(resolve(name).map_err(|e| format!("on_partner_lost: {e}"))?),
    };
    let mut model = match &req.profile {
        Some(p) => p.parse::<corral_sim::Profile>().map_err(|e| e.to_string())?,
        None => corral_sim::Profile::Thesis,
    }
    .params();
    if let Some(params) = &req.parameters {
        if params.len() > 64 {
            return Err(format!("parameters has {} entries; the limit is 64", params.len()));
        }
        for (k, v) in params {
            model.set(k, v.clone()).map_err(|e| format!("parameters: {e}"))?;
        }
    }
    Ok(RoomSpec {
        model,
        kind: req.kind.clone(),
        conditions_source: conditions.source.clone(),
        conditions,
        trials,
        seats,
        time_limit_s: req.time_limit_s.map(|t| in_range("time_limit_s", Some(t), 60.0, 0.02, 3600.0)).transpose()?,
        countdown_s: in_range("countdown_s", req.countdown_s, 3.0, 0.0, 60.0)?,
        inter_trial_s: in_range("inter_trial_s", req.inter_trial_s, 3.0, 0.0, 600.0)?,
        grace_s: in_range("grace_s", req.grace_s, defaults.grace_s, 0.02, 3600.0)?,
        seed: req.seed.unwrap_or(0),
        repeat: req.repeat.unwrap_or(false),
        break_every: req.break_every.unwrap_or(0),
        break_s: in_range("break_s", req.break_s, 30.0, 0.0, 1800.0)?,
        study_id: None,
        block: req.block.clone(),
        participants: Vec::new(),
        // An admin's or the server's own room, or one opened through the public API; the
        // demo room and the participant flow say what theirs are for.
        purpose: if caller == Caller::Trusted { "admin" } else { "public" }.into(),
        lobby_timeout_s: defaults.idle_s,
        unwatched_end_s: (caller != Caller::Trusted).then_some(defaults.idle_s),
        log_trials: true,
        on_partner_lost,
        partner_replaced: req.partner_replaced,
        pause_when_hidden: req.pause_when_hidden.unwrap_or(false),
        cow_markers: req.cow_markers.unwrap_or(false),
        readable_cows: req.readable_cows.unwrap_or(true),
        attention: req.attention.clone().unwrap_or_default(),
    })
}

/// The demo room: two SCA AAs herding iniExperimentC, over and over (never ended for
/// want of watchers), its trials not logged (`log_trials`).
pub fn demo_spec(defaults: RoomDefaults) -> RoomSpec {
    resolve(
        RoomRequest { kind: "aa-aa".into(), repeat: Some(true), time_limit_s: Some(120.0), ..Default::default() },
        defaults,
        Caller::Trusted,
    )
    .map(|spec| RoomSpec { purpose: "demo".into(), log_trials: false, ..spec })
    .expect("the demo spec is valid")
}
