//! Loader for the original Unity "iniData" condition files
//! (`reference-data/conditions/`): one trial per row, named columns.
//!
//! Layout: `trial_id, cond_info, trial_length, num_players, num_herder_agents,
//! num_targets, num_obstacles`, then `pK_x, pK_z, pK_ang` per player and
//! `haK_x, haK_z, haK_ang` per artificial herder (K numbers the herder slots; the
//! original simulator's `sim-parameters` files name them `hK_x, hK_z, hK_ang`), then
//! `tK_x, tK_z` per target slot, then optionally the AA's DPMP parameters
//! (`offset, stop_dist, b, k_goal, c1, c2, k_targ, c3, c4, c5, k_czone, c6, c7, k_obs, c8, c9`).
//! Unity `z` is the plane's `y`; angles are degrees of Unity yaw.
//!
//! The human–AA files write only the used target slots and pad the row's end with
//! empty fields; such "compact" rows are read positionally (a row whose trailing empty
//! fields number exactly the unused target columns).
//!
//! Parsing works on text, not files: the caller reads the file and passes its name.

// A located error is large (file, line, column, name) but only ever built once, on the
// way out of a load: not worth a box at every call site.
#![allow(clippy::result_large_err)]

use crate::params::{DpmpParams, WorldParams};
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;

/// What is wrong with a condition file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConditionErrorKind {
    /// A column the row needs is not in the header.
    #[error("missing column `{0}`")]
    MissingColumn(String),
    /// The row ends before a needed field.
    #[error("missing value for `{0}`")]
    MissingValue(String),
    /// The field does not parse.
    #[error("`{value}` in `{column}` is not a {expected}")]
    NotANumber { column: String, value: String, expected: &'static str },
    /// A TA starts inside the CZ (it would count as contained at once).
    #[error("target {target} starts at ({x:.2}, {y:.2}), inside the containment zone (radius {radius} m)")]
    TargetInsideCz { target: usize, x: f64, y: f64, radius: f64 },
    /// A start position outside the walls.
    #[error("{what} starts at ({x:.2}, {y:.2}), outside the field (x in [-{hw}, {hw}], y in [-{hd}, {hd}])")]
    OutsideField { what: String, x: f64, y: f64, hw: f64, hd: f64 },
    /// `num_targets` (or herders) exceeds the slots the header provides.
    #[error("{count} {what} but the header has slots for {slots}")]
    TooMany { what: &'static str, count: usize, slots: usize },
    /// A count or time that makes no sense.
    #[error("{0}")]
    Invalid(String),
    /// The CSV itself is broken.
    #[error("malformed CSV: {0}")]
    Csv(String),
    /// No trial rows.
    #[error("the file has no trial rows")]
    Empty,
}

/// A condition-file error, located: `file:line:column (name): what is wrong`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConditionError {
    /// The file name given to the loader.
    pub file: String,
    /// 1-based line.
    pub line: u64,
    /// 1-based column (field) number, when one field is at fault.
    pub column: Option<usize>,
    /// Name of that column.
    pub column_name: Option<String>,
    /// What is wrong.
    pub kind: ConditionErrorKind,
}

impl fmt::Display for ConditionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.file, self.line)?;
        if let Some(c) = self.column {
            write!(f, ":{c}")?;
        }
        if let Some(n) = &self.column_name {
            write!(f, " (column `{n}`)")?;
        }
        write!(f, ": {}", self.kind)
    }
}

/// A herder slot's start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HerderStart {
    /// Slot number K of `pK_*` / `haK_*`.
    pub slot: usize,
    /// `true` for a player slot (`pK`), `false` for an artificial herder (`haK`).
    pub player: bool,
    /// Start position on the plane, m.
    pub pos: DVec2,
    /// Start heading, radians.
    pub heading: f64,
}

/// One trial's initial conditions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialCondition {
    /// `trial_id`.
    pub trial_id: u32,
    /// `cond_info`, as written.
    pub cond_info: String,
    /// `trial_length`, s.
    pub trial_length_s: f64,
    /// Herder slots ordered by slot number (players and AAs interleaved as numbered).
    pub herders: Vec<HerderStart>,
    /// TA starts, m.
    pub targets: Vec<DVec2>,
    /// The AA's DPMP parameters when the file carries them.
    pub dpmp: Option<DpmpParams>,
    /// 1-based line of the row in its file.
    pub line: u64,
}

/// A whole condition file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionSet {
    /// The file name given to the loader (provenance).
    pub source: String,
    /// Rows in file order.
    pub trials: Vec<TrialCondition>,
}

impl ConditionSet {
    /// The trial with `trial_id`.
    pub fn trial(&self, id: u32) -> Option<&TrialCondition> {
        self.trials.iter().find(|t| t.trial_id == id)
    }
}

const DPMP_COLUMNS: [&str; 16] =
    ["offset", "stop_dist", "b", "k_goal", "c1", "c2", "k_targ", "c3", "c4", "c5", "k_czone", "c6", "c7", "k_obs", "c8", "c9"];

struct Row<'a> {
    file: &'a str,
    line: u64,
    header: &'a HashMap<String, usize>,
    fields: &'a csv::StringRecord,
}

impl Row<'_> {
    fn err(&self, col: Option<(usize, &str)>, kind: ConditionErrorKind) -> ConditionError {
        ConditionError {
            file: self.file.to_string(),
            line: self.line,
            column: col.map(|(i, _)| i + 1),
            column_name: col.map(|(_, n)| n.to_string()),
            kind,
        }
    }
    fn index(&self, name: &str) -> Result<usize, ConditionError> {
        self.header.get(name).copied().ok_or_else(|| ConditionError {
            file: self.file.to_string(),
            line: 1,
            column: None,
            column_name: None,
            kind: ConditionErrorKind::MissingColumn(name.to_string()),
        })
    }
    fn raw_at(&self, i: usize, name: &str) -> Result<&str, ConditionError> {
        match self.fields.get(i).map(str::trim) {
            Some(s) if !s.is_empty() => Ok(s),
            _ => Err(self.err(Some((i, name)), ConditionErrorKind::MissingValue(name.to_string()))),
        }
    }
    fn f64_at(&self, i: usize, name: &str) -> Result<f64, ConditionError> {
        let s = self.raw_at(i, name)?;
        s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
            self.err(Some((i, name)), ConditionErrorKind::NotANumber { column: name.into(), value: s.into(), expected: "number" })
        })
    }
    fn f64(&self, name: &str) -> Result<f64, ConditionError> {
        self.f64_at(self.index(name)?, name)
    }
    fn count(&self, name: &str) -> Result<usize, ConditionError> {
        let i = self.index(name)?;
        let s = self.raw_at(i, name)?;
        s.parse::<usize>().map_err(|_| {
            self.err(
                Some((i, name)),
                ConditionErrorKind::NotANumber { column: name.into(), value: s.into(), expected: "whole number" },
            )
        })
    }
}

/// Parses a condition file's text. `file` names it in errors and provenance.
pub fn parse_conditions(file: &str, text: &str, field: &WorldParams) -> Result<ConditionSet, ConditionError> {
    let mut rdr = csv::ReaderBuilder::new().flexible(true).has_headers(true).from_reader(text.as_bytes());
    let csv_err = |e: csv::Error| {
        let line = e.position().map_or(1, |p| p.line());
        ConditionError { file: file.into(), line, column: None, column_name: None, kind: ConditionErrorKind::Csv(e.to_string()) }
    };
    let header_rec = rdr.headers().map_err(csv_err)?.clone();
    let header: HashMap<String, usize> = header_rec.iter().enumerate().map(|(i, h)| (h.trim().to_string(), i)).collect();
    // Herder slots from the header: pK_x (player), haK_x or hK_x (artificial).
    let mut slots: Vec<Slot> = header
        .keys()
        .filter_map(|h| {
            let rest = h.strip_suffix("_x")?;
            let (prefix, player, k) = if let Some(k) = rest.strip_prefix("ha") {
                ("ha", false, k)
            } else if let Some(k) = rest.strip_prefix('h') {
                ("h", false, k)
            } else {
                ("p", true, rest.strip_prefix('p')?)
            };
            Some(Slot { k: k.parse().ok()?, player, prefix })
        })
        .collect();
    slots.sort_by_key(|s| (s.k, !s.player));
    let target_slots = (1..).take_while(|k| header.contains_key(&format!("t{k}_x"))).count();
    let mut trials = Vec::new();
    for rec in rdr.records() {
        let fields = rec.map_err(csv_err)?;
        let line = fields.position().map_or(0, |p| p.line());
        if fields.iter().all(|f| f.trim().is_empty()) {
            continue;
        }
        let row = Row { file, line, header: &header, fields: &fields };
        trials.push(parse_row(&row, &slots, target_slots, field)?);
    }
    if trials.is_empty() {
        return Err(ConditionError {
            file: file.into(),
            line: 1,
            column: None,
            column_name: None,
            kind: ConditionErrorKind::Empty,
        });
    }
    Ok(ConditionSet { source: file.to_string(), trials })
}

/// A herder slot of the header: `pK`, `haK` or `hK`.
struct Slot {
    k: usize,
    player: bool,
    prefix: &'static str,
}

fn parse_row(row: &Row, slots: &[Slot], target_slots: usize, field: &WorldParams) -> Result<TrialCondition, ConditionError> {
    let trial_id = row.count("trial_id")? as u32;
    let cond_info = row.fields.get(row.index("cond_info")?).unwrap_or("").trim().to_string();
    let trial_length_s = row.f64("trial_length")?;
    if trial_length_s <= 0.0 {
        let i = row.index("trial_length")?;
        return Err(row.err(Some((i, "trial_length")), ConditionErrorKind::Invalid("trial_length must be positive".into())));
    }
    let n_players = row.count("num_players")?;
    let n_aa = row.count("num_herder_agents")?;
    let n_targets = row.count("num_targets")?;
    let player_slots: Vec<&Slot> = slots.iter().filter(|s| s.player).collect();
    let aa_slots: Vec<&Slot> = slots.iter().filter(|s| !s.player).collect();
    let too_many = |col: &str, what, count, slots| {
        let i = row.index(col).unwrap_or(0);
        row.err(Some((i, col)), ConditionErrorKind::TooMany { what, count, slots })
    };
    if n_players > player_slots.len() {
        return Err(too_many("num_players", "players", n_players, player_slots.len()));
    }
    if n_aa > aa_slots.len() {
        return Err(too_many("num_herder_agents", "artificial herders", n_aa, aa_slots.len()));
    }
    if n_targets > target_slots {
        return Err(too_many("num_targets", "targets", n_targets, target_slots));
    }
    if n_players + n_aa == 0 {
        let i = row.index("num_players")?;
        return Err(row.err(Some((i, "num_players")), ConditionErrorKind::Invalid("a trial needs at least one herder".into())));
    }
    let in_field = |p: DVec2| p.x.abs() <= field.half_width && p.y.abs() <= field.half_depth;
    let outside = |what: String, col: &str, p: DVec2| {
        let i = row.index(col).unwrap_or(0);
        row.err(
            Some((i, col)),
            ConditionErrorKind::OutsideField { what, x: p.x, y: p.y, hw: field.half_width, hd: field.half_depth },
        )
    };
    let mut herders = Vec::new();
    for slot in player_slots[..n_players].iter().chain(&aa_slots[..n_aa]) {
        let (k, player) = (slot.k, slot.player);
        let pre = format!("{}{k}", slot.prefix);
        let (cx, cz, ca) = (format!("{pre}_x"), format!("{pre}_z"), format!("{pre}_ang"));
        let pos = DVec2::new(row.f64(&cx)?, row.f64(&cz)?);
        if !in_field(pos) {
            return Err(outside(format!("herder {pre}"), &cx, pos));
        }
        herders.push(HerderStart { slot: k, player, pos, heading: row.f64(&ca)?.to_radians() });
    }
    herders.sort_by_key(|h| h.slot);
    let mut targets = Vec::new();
    for k in 1..=n_targets {
        let (cx, cz) = (format!("t{k}_x"), format!("t{k}_z"));
        let pos = DVec2::new(row.f64(&cx)?, row.f64(&cz)?);
        if !in_field(pos) {
            return Err(outside(format!("target t{k}"), &cx, pos));
        }
        if pos.length() <= field.cz_radius {
            let i = row.index(&cx)?;
            return Err(row.err(
                Some((i, &cx)),
                ConditionErrorKind::TargetInsideCz { target: k, x: pos.x, y: pos.y, radius: field.cz_radius },
            ));
        }
        targets.push(pos);
    }
    let dpmp = parse_dpmp(row, n_targets, target_slots)?;
    Ok(TrialCondition { trial_id, cond_info, trial_length_s, herders, targets, dpmp, line: row.line })
}

/// The trailing DPMP block, if the header has it. The original columns map onto
/// [`DpmpParams`] by the Unity code's groups: goal `k_goal, c1, c2` -> `k_g, c1, c2`;
/// target repeller `k_targ, c3, c4` -> `k_t, c3, c4`; CZ repeller (eq. 4.6)
/// `k_czone, c6, c7` -> `k_cz, c5_cz, c6_cz`; obstacles (other TAs and herders, eq. 6.2)
/// `k_obs, c8, c9` -> `k_o, c5, c6`; `offset`, `b` as named. `stop_dist` (undocumented,
/// SPEC §4) and the file's `c5` (no term of the model reads it) are not used.
fn parse_dpmp(row: &Row, n_targets: usize, target_slots: usize) -> Result<Option<DpmpParams>, ConditionError> {
    let Some(&first) = row.header.get(DPMP_COLUMNS[0]) else {
        return Ok(None);
    };
    let unused = 2 * (target_slots - n_targets);
    let trailing_empty = row.fields.iter().rev().take_while(|f| f.trim().is_empty()).count();
    let shift = if unused > 0 && trailing_empty == unused { unused } else { 0 };
    let mut v = [0.0; 16];
    for (j, name) in DPMP_COLUMNS.iter().enumerate() {
        let named = row.header.get(*name).copied().unwrap_or(first + j);
        v[j] = row.f64_at(named - shift, name)?;
    }
    let d = DpmpParams::default();
    Ok(Some(DpmpParams {
        offset: v[0],
        b: v[2],
        k_g: v[3],
        c1: v[4],
        c2: v[5],
        k_t: v[6],
        c3: v[7],
        c4: v[8],
        k_cz: v[10],
        c5_cz: v[11],
        c6_cz: v[12],
        k_o: v[13],
        c5: v[14],
        c6: v[15],
        ..d
    }))
}

/// Parses `trialTAConditions.csv` (`Trial, TACondition`): trial id -> number of targets.
pub fn parse_ta_conditions(file: &str, text: &str) -> Result<Vec<(u32, usize)>, ConditionError> {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate().skip(1) {
        if l.trim().is_empty() {
            continue;
        }
        let mut it = l.split(',');
        let bad = |col: usize, name: &str, v: &str| ConditionError {
            file: file.into(),
            line: i as u64 + 1,
            column: Some(col),
            column_name: Some(name.into()),
            kind: ConditionErrorKind::NotANumber { column: name.into(), value: v.into(), expected: "whole number" },
        };
        let a = it.next().unwrap_or("").trim();
        let b = it.next().unwrap_or("").trim();
        out.push((a.parse().map_err(|_| bad(1, "Trial", a))?, b.parse().map_err(|_| bad(2, "TACondition", b))?));
    }
    Ok(out)
}

/// Fresh two-herder starts drawn like the thesis' iniExperimentC rows (herders within
/// ±50 × ±40 m, 3–5 TAs within ±40 × ±30 m, each at least 10 m from the CZ centre and
/// 5 m from either herder, headings uniform): training episodes that are not the
/// evaluation conditions. The same `seed` gives the same rows.
pub fn random_two_herder_rows(n: usize, seed: u64, trial_length_s: f64) -> ConditionSet {
    use rand_core::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let trials = (0..n)
        .map(|i| {
            let herders: Vec<HerderStart> = (1..=2)
                .map(|slot| HerderStart {
                    slot,
                    player: true,
                    pos: DVec2::new(unit() * 100.0 - 50.0, unit() * 80.0 - 40.0),
                    heading: (unit() * 360.0 - 180.0).to_radians(),
                })
                .collect();
            let n_targets = 3 + (unit() * 3.0) as usize;
            let mut targets = Vec::with_capacity(n_targets);
            while targets.len() < n_targets.min(5) {
                let p = DVec2::new(unit() * 80.0 - 40.0, unit() * 60.0 - 30.0);
                if p.length() >= 10.0 && herders.iter().all(|h| (h.pos - p).length() >= 5.0) {
                    targets.push(p);
                }
            }
            TrialCondition {
                trial_id: i as u32 + 1,
                cond_info: format!("random:{seed}"),
                trial_length_s,
                herders,
                targets,
                dpmp: None,
                line: 0,
            }
        })
        .collect();
    ConditionSet { source: format!("random-{n}-{seed}"), trials }
}

#[cfg(test)]
mod random_tests {
    #[test]
    fn random_rows_are_reproducible_and_valid() {
        let a = super::random_two_herder_rows(200, 4, 300.0);
        assert_eq!(a, super::random_two_herder_rows(200, 4, 300.0));
        assert_ne!(a.trials, super::random_two_herder_rows(200, 5, 300.0).trials);
        for t in &a.trials {
            assert_eq!(t.herders.len(), 2);
            assert!((3..=5).contains(&t.targets.len()));
            assert!(t.targets.iter().all(|p| p.length() >= 10.0 && p.x.abs() <= 40.0 && p.y.abs() <= 30.0));
        }
    }
}

/// A mean human trajectory (`reference-data/mean-human-trajectories/`, columns
/// `index, P1xpos, P1zpos`): its points on the plane, in order.
pub fn parse_mean_trajectory(file: &str, text: &str) -> Result<Vec<DVec2>, ConditionError> {
    let mut rdr = csv::ReaderBuilder::new().has_headers(true).from_reader(text.as_bytes());
    let fail = |line: u64, kind| ConditionError { file: file.into(), line, column: None, column_name: None, kind };
    let header = rdr.headers().map_err(|e| fail(1, ConditionErrorKind::Csv(e.to_string())))?.clone();
    let col = |name: &str| {
        header.iter().position(|h| h.trim() == name).ok_or_else(|| fail(1, ConditionErrorKind::MissingColumn(name.into())))
    };
    let (cx, cz) = (col("P1xpos")?, col("P1zpos")?);
    let mut points = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| fail(e.position().map_or(0, |p| p.line()), ConditionErrorKind::Csv(e.to_string())))?;
        let line = rec.position().map_or(0, |p| p.line());
        let num = |i: usize, name: &str| {
            let v = rec.get(i).unwrap_or("").trim();
            v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| ConditionError {
                file: file.into(),
                line,
                column: Some(i + 1),
                column_name: Some(name.into()),
                kind: ConditionErrorKind::NotANumber { column: name.into(), value: v.into(), expected: "number" },
            })
        };
        points.push(DVec2::new(num(cx, "P1xpos")?, num(cz, "P1zpos")?));
    }
    if points.len() < 2 {
        return Err(fail(1, ConditionErrorKind::Invalid("a trajectory needs at least two points".into())));
    }
    Ok(points)
}

/// The thesis' start convention for comparing a simulated herder with a mean human
/// trajectory (ch. 4.1.4): start at the trajectory's first point, heading along its
/// tangent there — the bearing from the first point to the first point at least
/// `tangent_m` metres from it. `None` when the trajectory never moves that far.
pub fn trajectory_start(points: &[DVec2], tangent_m: f64) -> Option<(DVec2, f64)> {
    let start = *points.first()?;
    let ahead = points.iter().find(|p| (**p - start).length() >= tangent_m)?;
    Some((start, crate::geom::bearing(*ahead - start)))
}

/// What [`random_rows`] draws.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomSpec {
    /// Rows.
    pub n: usize,
    /// Seed: the same spec gives the same rows.
    pub seed: u64,
    /// Herders per row, drawn uniformly from this inclusive range (1 or 2).
    pub herders: (usize, usize),
    /// TAs per row, drawn uniformly from this inclusive range (1 to 5).
    pub targets: (usize, usize),
    /// `trial_length` of every row, s.
    pub trial_length_s: f64,
}

/// Fresh condition rows for robustness runs: herders (player slots) anywhere within
/// ±55 × ±40 m, TAs within ±50 × ±38 m (wider than the thesis' ±40 × ±30, so walls and
/// corners are reached), each TA at least 10 m from the CZ centre and 5 m from every
/// herder, headings uniform.
pub fn random_rows(spec: &RandomSpec) -> ConditionSet {
    use rand_core::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(spec.seed);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let pick = |lo: usize, hi: usize, u: f64| lo + ((u * (hi - lo + 1) as f64) as usize).min(hi - lo);
    let trials = (0..spec.n)
        .map(|i| {
            let n_h = pick(spec.herders.0, spec.herders.1, unit());
            let n_t = pick(spec.targets.0, spec.targets.1, unit());
            let herders: Vec<HerderStart> = (1..=n_h)
                .map(|slot| HerderStart {
                    slot,
                    player: true,
                    pos: DVec2::new(unit() * 110.0 - 55.0, unit() * 80.0 - 40.0),
                    heading: (unit() * 360.0 - 180.0).to_radians(),
                })
                .collect();
            let mut targets = Vec::with_capacity(n_t);
            while targets.len() < n_t {
                let p = DVec2::new(unit() * 100.0 - 50.0, unit() * 76.0 - 38.0);
                if p.length() >= 10.0 && herders.iter().all(|h| (h.pos - p).length() >= 5.0) {
                    targets.push(p);
                }
            }
            TrialCondition {
                trial_id: i as u32 + 1,
                cond_info: format!("random:{}", spec.seed),
                trial_length_s: spec.trial_length_s,
                herders,
                targets,
                dpmp: None,
                line: i as u64 + 2,
            }
        })
        .collect();
    ConditionSet { source: format!("random-{}-{}", spec.n, spec.seed), trials }
}

/// Writes rows in the original iniData layout (player slots `pK`, up to two herders and
/// five target slots; unused slots 0), readable by [`parse_conditions`] and by Unity.
pub fn to_csv(set: &ConditionSet) -> String {
    let slots = set.trials.iter().map(|t| t.herders.len()).max().unwrap_or(1).max(1);
    let tslots = set.trials.iter().map(|t| t.targets.len()).max().unwrap_or(1).max(1);
    let mut out = String::from("trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles");
    for k in 1..=slots {
        out.push_str(&format!(",p{k}_x,p{k}_z,p{k}_ang"));
    }
    for k in 1..=tslots {
        out.push_str(&format!(",t{k}_x,t{k}_z"));
    }
    out.push('\n');
    for t in &set.trials {
        out.push_str(&format!("{},{},{},{},0,{},0", t.trial_id, t.cond_info, t.trial_length_s, t.herders.len(), t.targets.len()));
        for k in 0..slots {
            match t.herders.get(k) {
                Some(h) => out.push_str(&format!(",{},{},{}", h.pos.x, h.pos.y, h.heading.to_degrees())),
                None => out.push_str(",0,0,0"),
            }
        }
        for k in 0..tslots {
            let p = t.targets.get(k).copied().unwrap_or(DVec2::ZERO);
            out.push_str(&format!(",{},{}", p.x, p.y));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod generator_tests {
    use super::*;

    #[test]
    fn random_rows_round_trip_through_the_file_format() {
        let spec = RandomSpec { n: 50, seed: 3, herders: (1, 2), targets: (1, 5), trial_length_s: 300.0 };
        let set = random_rows(&spec);
        assert_eq!(set, random_rows(&spec));
        let counts: Vec<(usize, usize)> = set.trials.iter().map(|t| (t.herders.len(), t.targets.len())).collect();
        assert!(counts.iter().any(|c| c.0 == 1) && counts.iter().any(|c| c.0 == 2));
        assert!(counts.iter().any(|c| c.1 == 1) && counts.iter().any(|c| c.1 == 5));
        let back = parse_conditions("r.csv", &to_csv(&set), &WorldParams::default()).unwrap();
        assert_eq!(back.trials.len(), 50);
        for (a, b) in set.trials.iter().zip(&back.trials) {
            assert_eq!((a.trial_id, a.herders.len(), a.targets.len()), (b.trial_id, b.herders.len(), b.targets.len()));
            assert!((a.herders[0].pos - b.herders[0].pos).length() < 1e-9);
            assert!((a.herders[0].heading - b.herders[0].heading).abs() < 1e-9);
            assert!((a.targets[0] - b.targets[0]).length() < 1e-9);
        }
    }
}
