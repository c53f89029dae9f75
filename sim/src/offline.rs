//! Offline analysis of recorded trials (SPEC §5.2, §7; thesis ch. 3.3.2, 5.1.1, table 5.1,
//! appendix A): the 36 target-selection policies that predict a whole selection order from
//! a trial record, their scoring against the observed orders (non-exclusive and ranked
//! mutually exclusive accuracy), and the DTW distance the trajectory fits minimise.
//!
//! # The 36 policies
//! `timing x extremum x measure`, each with and without the collinear rule:
//! - timing: **initial** (the whole order from the start state: the herder's start position
//!   and the TAs' starts), **successive** (the first TA from the start state, each next one
//!   from the state at the tick the herder first engaged the previous one, i.e. came within
//!   the engagement radius), **dynamic** (each next one from the state at the tick the previous
//!   one was first contained);
//! - extremum: **closest** or **furthest**;
//! - measure: **distance** (Euclidean, TA to herder), **angle** (angular distance TA to herder
//!   seen from the CZ centre) or **cz** (TA to the CZ centre);
//! - **collinear**: among the remaining TAs within `collinear_deg` (18.9 deg, ch. 5) of the
//!   pick, seen from the CZ, the one furthest from the CZ goes first (TAs inside the CZ
//!   neither group nor get regrouped, as in the online SCA of `selection`).
//!
//! With several herders every policy keeps the thesis' co-herder rule (ch. 6.1.1): only TAs
//! at least as close to this herder as to any other are candidates; when none is, the one
//! furthest from the others. **[decision]** When a predicted TA was never engaged (never
//! contained) in the record, the next choice uses the record's last tick.
//!
//! # Scoring
//! A prediction matches an observed order when its first `observed.len()` entries equal the
//! observed order exactly (single-herder trials engage every TA, so this is the whole
//! sequence; a co-herder engages only its share). Empty observed orders are not scored.
//! Policies are ranked by their non-exclusive count (ties: canonical order), and each
//! trial's exclusive credit goes to the first ranked policy that matches it, else to "other".
//!
//! Pure: no I/O. Arrays are tick-major: `herders[tick * n_herders + h]`.

use crate::geom::angular_distance;
use crate::selection::argmin;
use glam::DVec2;
use std::fmt;
use std::str::FromStr;

/// When a policy's choices are made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Timing {
    /// Every choice from the start state.
    Initial,
    /// Each next choice when the previous pick was first engaged.
    Successive,
    /// Each next choice when the previous pick was first contained.
    Dynamic,
}

/// Which end of the measure a policy prefers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Extremum {
    /// Smallest measure first.
    Closest,
    /// Largest measure first.
    Furthest,
}

/// What a policy measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Measure {
    /// Euclidean distance from the herder.
    Distance,
    /// Angular distance from the herder, seen from the CZ centre.
    Angle,
    /// Distance from the CZ centre.
    Cz,
}

/// One of the 36 offline policies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct OfflinePolicy {
    /// When choices are made.
    pub timing: Timing,
    /// Closest or furthest.
    pub extremum: Extremum,
    /// The measure.
    pub measure: Measure,
    /// With the collinear rule.
    pub collinear: bool,
}

impl OfflinePolicy {
    /// All 36 in canonical order: timing, then plain before collinear, then measure, then extremum.
    pub fn all() -> Vec<OfflinePolicy> {
        let mut v = Vec::with_capacity(36);
        for timing in [Timing::Initial, Timing::Successive, Timing::Dynamic] {
            for collinear in [false, true] {
                for measure in [Measure::Distance, Measure::Angle, Measure::Cz] {
                    for extremum in [Extremum::Closest, Extremum::Furthest] {
                        v.push(OfflinePolicy { timing, extremum, measure, collinear });
                    }
                }
            }
        }
        v
    }

    /// Machine name, e.g. `successive-collinear-closest-angle` (SCA).
    pub fn name(&self) -> String {
        let t = match self.timing {
            Timing::Initial => "initial",
            Timing::Successive => "successive",
            Timing::Dynamic => "dynamic",
        };
        let e = match self.extremum {
            Extremum::Closest => "closest",
            Extremum::Furthest => "furthest",
        };
        let m = match self.measure {
            Measure::Distance => "distance",
            Measure::Angle => "angle",
            Measure::Cz => "cz",
        };
        if self.collinear { format!("{t}-collinear-{e}-{m}") } else { format!("{t}-{e}-{m}") }
    }

    /// Table 5.1's wording, e.g. "Successive Collinear Closest Angle From Herder".
    pub fn label(&self) -> String {
        let t = match self.timing {
            Timing::Initial => "Initial",
            Timing::Successive => "Successive",
            Timing::Dynamic => "Dynamic",
        };
        let e = match self.extremum {
            Extremum::Closest => "Closest",
            Extremum::Furthest => "Furthest",
        };
        let m = match self.measure {
            Measure::Distance => "Distance From Herder",
            Measure::Angle => "Angle From Herder",
            Measure::Cz => "From Containment Zone",
        };
        let c = if self.collinear { " Collinear" } else { "" };
        format!("{t}{c} {e} {m}")
    }
}

impl fmt::Display for OfflinePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// A name that is not one of the 36.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown offline policy `{0}` (expected e.g. successive-collinear-closest-angle)")]
pub struct UnknownOfflinePolicy(pub String);

impl FromStr for OfflinePolicy {
    type Err = UnknownOfflinePolicy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim().to_ascii_lowercase();
        Self::all().into_iter().find(|p| p.name() == s).ok_or(UnknownOfflinePolicy(s))
    }
}

/// Thresholds of the offline analysis.
#[derive(Clone, Debug, PartialEq)]
pub struct OfflineParams {
    /// A herder within this distance of a TA is engaging it, m (the influence radius).
    pub engagement_radius: f64,
    /// Collinear threshold, degrees (18.9 in ch. 5).
    pub collinear_deg: f64,
    /// CZ radius, m.
    pub cz_radius: f64,
}

impl Default for OfflineParams {
    fn default() -> Self {
        Self { engagement_radius: 10.0, collinear_deg: 18.9, cz_radius: 4.0 }
    }
}

/// What is wrong with a trial record.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecordError {
    /// Array lengths that do not fit `ticks x agents`.
    #[error("{what}: {len} entries is not {ticks} ticks x {per_tick}")]
    Shape { what: &'static str, len: usize, ticks: usize, per_tick: usize },
    /// No ticks, herders or targets.
    #[error("a record needs at least one tick, one herder and one target")]
    Empty,
    /// A herder index out of range.
    #[error("herder {0} out of range ({1} herders)")]
    Herder(usize, usize),
}

/// A recorded trial: positions per tick and the contained flags of the TAs.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialRecord {
    n_herders: usize,
    n_targets: usize,
    herders: Vec<DVec2>,
    targets: Vec<DVec2>,
    contained: Vec<bool>,
}

impl TrialRecord {
    /// A record from tick-major arrays; `contained` may be empty (then no TA is ever
    /// contained and dynamic policies decide at the last tick).
    pub fn new(
        n_herders: usize,
        n_targets: usize,
        herders: Vec<DVec2>,
        targets: Vec<DVec2>,
        contained: Vec<bool>,
    ) -> Result<Self, RecordError> {
        if n_herders == 0 || n_targets == 0 || herders.is_empty() {
            return Err(RecordError::Empty);
        }
        let ticks = herders.len() / n_herders;
        if herders.len() != ticks * n_herders {
            return Err(RecordError::Shape { what: "herders", len: herders.len(), ticks, per_tick: n_herders });
        }
        if targets.len() != ticks * n_targets {
            return Err(RecordError::Shape { what: "targets", len: targets.len(), ticks, per_tick: n_targets });
        }
        if !contained.is_empty() && contained.len() != ticks * n_targets {
            return Err(RecordError::Shape { what: "contained", len: contained.len(), ticks, per_tick: n_targets });
        }
        Ok(Self { n_herders, n_targets, herders, targets, contained })
    }

    /// A record from flat `x, y` pairs (tick-major, as numpy lays out `(ticks, agents, 2)`).
    pub fn from_xy(
        n_herders: usize,
        n_targets: usize,
        herders_xy: &[f64],
        targets_xy: &[f64],
        contained: Vec<bool>,
    ) -> Result<Self, RecordError> {
        let pairs = |v: &[f64]| v.chunks_exact(2).map(|c| DVec2::new(c[0], c[1])).collect::<Vec<_>>();
        let whole = |v: &[f64]| v.chunks_exact(2).remainder().is_empty();
        if !whole(herders_xy) || !whole(targets_xy) {
            return Err(RecordError::Empty);
        }
        Self::new(n_herders, n_targets, pairs(herders_xy), pairs(targets_xy), contained)
    }

    /// Ticks recorded.
    pub fn ticks(&self) -> usize {
        self.herders.len() / self.n_herders
    }
    /// Herder slots.
    pub fn n_herders(&self) -> usize {
        self.n_herders
    }
    /// TA slots.
    pub fn n_targets(&self) -> usize {
        self.n_targets
    }
    /// Herder `h` at `tick`.
    pub fn herder(&self, tick: usize, h: usize) -> DVec2 {
        self.herders[tick * self.n_herders + h]
    }
    /// TA `t` at `tick`.
    pub fn target(&self, tick: usize, t: usize) -> DVec2 {
        self.targets[tick * self.n_targets + t]
    }

    /// Per TA: the first tick herder `h` was within `radius` of it.
    pub fn first_engaged(&self, h: usize, radius: f64) -> Vec<Option<usize>> {
        let r2 = radius * radius;
        (0..self.n_targets)
            .map(|t| (0..self.ticks()).find(|&k| (self.herder(k, h) - self.target(k, t)).length_squared() < r2))
            .collect()
    }

    /// Per TA: the first tick it was contained.
    pub fn first_contained(&self) -> Vec<Option<usize>> {
        if self.contained.is_empty() {
            return vec![None; self.n_targets];
        }
        (0..self.n_targets).map(|t| (0..self.ticks()).find(|&k| self.contained[k * self.n_targets + t])).collect()
    }

    /// The TAs herder `h` engaged, in the order first engaged (ties: lower index first).
    pub fn engagement_order(&self, h: usize, radius: f64) -> Vec<usize> {
        let first = self.first_engaged(h, radius);
        let mut v: Vec<(usize, usize)> = first.iter().enumerate().filter_map(|(t, k)| k.map(|k| (k, t))).collect();
        v.sort_unstable();
        v.into_iter().map(|(_, t)| t).collect()
    }
}

/// The whole selection order `policy` predicts for herder `h` of `record`.
pub fn predict(policy: OfflinePolicy, record: &TrialRecord, h: usize, params: &OfflineParams) -> Vec<usize> {
    let events = Events::of(record, h, params);
    predict_with(policy, record, h, params, &events)
}

/// The per-trial facts every policy needs, computed once.
struct Events {
    engaged: Vec<Option<usize>>,
    contained: Vec<Option<usize>>,
}

impl Events {
    fn of(record: &TrialRecord, h: usize, params: &OfflineParams) -> Self {
        Self { engaged: record.first_engaged(h, params.engagement_radius), contained: record.first_contained() }
    }
}

fn predict_with(policy: OfflinePolicy, record: &TrialRecord, h: usize, params: &OfflineParams, ev: &Events) -> Vec<usize> {
    let last = record.ticks() - 1;
    let mut remaining: Vec<usize> = (0..record.n_targets()).collect();
    let mut order = Vec::with_capacity(remaining.len());
    let mut tick = 0;
    while !remaining.is_empty() {
        let pick = choose(policy, record, h, tick, &remaining, params);
        order.push(pick);
        remaining.retain(|&t| t != pick);
        tick = match policy.timing {
            Timing::Initial => 0,
            Timing::Successive => ev.engaged[pick].unwrap_or(last),
            Timing::Dynamic => ev.contained[pick].unwrap_or(last),
        };
    }
    order
}

fn choose(policy: OfflinePolicy, rec: &TrialRecord, h: usize, tick: usize, remaining: &[usize], p: &OfflineParams) -> usize {
    let others: Vec<DVec2> = (0..rec.n_herders()).filter(|&o| o != h).map(|o| rec.herder(tick, o)).collect();
    let chooser = Chooser {
        me: rec.herder(tick, h),
        others: &others,
        cz_radius: p.cz_radius,
        collinear_deg: p.collinear_deg,
        collinear_own_only: true,
    };
    chooser.pick(policy, |t| rec.target(tick, t), remaining).expect("remaining is not empty")
}

/// A herder choosing by one of the 36 policies' rules (their extremum, measure and
/// collinear rule; the timing is the caller's: which state it passes): where it and the
/// other herders stand, and the thresholds. The offline predictions and the human-like
/// herder (`humanlike`) both choose with it.
#[derive(Clone, Copy, Debug)]
pub struct Chooser<'a> {
    /// The choosing herder.
    pub me: DVec2,
    /// The other herders.
    pub others: &'a [DVec2],
    /// CZ radius, m.
    pub cz_radius: f64,
    /// Collinear threshold, degrees.
    pub collinear_deg: f64,
    /// The collinear group counts only TAs at least as close to `me` as to any other
    /// herder (the offline policies; `SelectionParams::collinear_own_only` online).
    pub collinear_own_only: bool,
}

impl Chooser<'_> {
    /// Distance from `p` to the nearest other herder (infinite when alone).
    fn distance_to_others(&self, p: DVec2) -> f64 {
        self.others.iter().map(|&o| (o - p).length()).fold(f64::INFINITY, f64::min)
    }

    /// The thesis' co-herder rule: a TA at `p` is this herder's to take.
    fn mine(&self, p: DVec2) -> bool {
        (self.me - p).length() <= self.distance_to_others(p)
    }

    /// One choice of `policy` among `remaining` (TA `t` at `pos(t)`): the co-herder rule
    /// first (when no TA is this herder's, the one furthest from the others), then
    /// [`Chooser::regroup`]. `None` when `remaining` is empty.
    pub fn pick(&self, policy: OfflinePolicy, pos: impl Fn(usize) -> DVec2, remaining: &[usize]) -> Option<usize> {
        let me = self.me;
        let measure = |t: usize| match policy.measure {
            Measure::Distance => (pos(t) - me).length(),
            Measure::Angle => angular_distance(pos(t), me),
            Measure::Cz => pos(t).length(),
        };
        let key = |t: usize| match policy.extremum {
            Extremum::Closest => measure(t),
            Extremum::Furthest => -measure(t),
        };
        let own = argmin(remaining.iter().copied().filter(|&t| self.mine(pos(t))), key);
        // All closer to another herder: the one furthest from them.
        let selected = own.or_else(|| argmin(remaining.iter().copied(), |t| -self.distance_to_others(pos(t))))?;
        Some(self.regroup(policy, selected, pos, remaining))
    }

    /// The collinear rule of `policy` (none: `selected` itself): among the `remaining`
    /// TAs within `collinear_deg` of `selected` seen from the CZ (only this herder's, with
    /// `collinear_own_only`), the one furthest from the CZ. TAs inside the CZ neither
    /// group nor get regrouped.
    pub fn regroup(&self, policy: OfflinePolicy, selected: usize, pos: impl Fn(usize) -> DVec2, remaining: &[usize]) -> usize {
        let at = pos(selected);
        if !policy.collinear || at.length() <= self.cz_radius {
            return selected;
        }
        let thr = self.collinear_deg.to_radians();
        let group = remaining.iter().copied().filter(|&t| {
            let p = pos(t);
            t == selected
                || ((!self.collinear_own_only || self.mine(p)) && p.length() > self.cz_radius && angular_distance(p, at) <= thr)
        });
        argmin(group, |t| -pos(t).length()).unwrap_or(selected)
    }
}

/// Whether `predicted` matches a non-empty `observed` order (its prefix of that length).
pub fn matches(predicted: &[usize], observed: &[usize]) -> bool {
    !observed.is_empty() && predicted.len() >= observed.len() && predicted[..observed.len()] == *observed
}

/// One policy's score over a set of trials.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyScore {
    /// The policy.
    pub policy: OfflinePolicy,
    /// Trials it predicted exactly (several policies may share a trial).
    pub non_exclusive: usize,
    /// Trials credited to it in the ranked, mutually exclusive pass.
    pub exclusive: usize,
}

/// Scores of a set of policies over a set of trials, ranked (table 5.1's layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Scores {
    /// Trials scored (non-empty observed orders).
    pub trials: usize,
    /// Ranked by non-exclusive count, ties in the given order.
    pub policies: Vec<PolicyScore>,
    /// Trials no policy predicted.
    pub other: usize,
}

/// One trial to score: the record, the herder, and the observed order (`None`: its
/// engagement order in the record).
pub struct ScoredTrial<'a> {
    /// The record.
    pub record: &'a TrialRecord,
    /// The herder slot whose order is scored.
    pub herder: usize,
    /// The observed order, or `None` to take the record's engagement order.
    pub observed: Option<Vec<usize>>,
}

/// Every policy's prediction for every trial: `[trial][policy]`.
pub fn predict_all(policies: &[OfflinePolicy], trials: &[ScoredTrial], params: &OfflineParams) -> Vec<Vec<Vec<usize>>> {
    trials
        .iter()
        .map(|t| {
            let ev = Events::of(t.record, t.herder, params);
            policies.iter().map(|&p| predict_with(p, t.record, t.herder, params, &ev)).collect()
        })
        .collect()
}

/// Scores `policies` over `trials` (see the module docs).
pub fn score(policies: &[OfflinePolicy], trials: &[ScoredTrial], params: &OfflineParams) -> Scores {
    let predictions = predict_all(policies, trials, params);
    let observed: Vec<Vec<usize>> = trials
        .iter()
        .map(|t| t.observed.clone().unwrap_or_else(|| t.record.engagement_order(t.herder, params.engagement_radius)))
        .collect();
    score_predictions(policies, &predictions, &observed)
}

/// Scores given predictions `[trial][policy]` against observed orders `[trial]`.
pub fn score_predictions(policies: &[OfflinePolicy], predictions: &[Vec<Vec<usize>>], observed: &[Vec<usize>]) -> Scores {
    let scored: Vec<usize> = (0..observed.len()).filter(|&i| !observed[i].is_empty()).collect();
    let hit = |i: usize, p: usize| matches(&predictions[i][p], &observed[i]);
    let non_exclusive: Vec<usize> = (0..policies.len()).map(|p| scored.iter().filter(|&&i| hit(i, p)).count()).collect();
    let mut rank: Vec<usize> = (0..policies.len()).collect();
    rank.sort_by_key(|&p| std::cmp::Reverse(non_exclusive[p])); // stable: ties keep the given order
    let mut exclusive = vec![0; policies.len()];
    let mut other = 0;
    for &i in &scored {
        match rank.iter().find(|&&p| hit(i, p)) {
            Some(&p) => exclusive[p] += 1,
            None => other += 1,
        }
    }
    Scores {
        trials: scored.len(),
        policies: rank
            .into_iter()
            .map(|p| PolicyScore { policy: policies[p], non_exclusive: non_exclusive[p], exclusive: exclusive[p] })
            .collect(),
        other,
    }
}

/// DTW between two sequences of `dim`-vectors (flat, row-major), with Euclidean point
/// distances: the sum of distances along the optimal alignment (appendix A.4; the
/// `similaritymeasures.dtw` convention). `O(len(a) * len(b))` time, `O(len(b))` memory.
/// Infinite when either is empty.
pub fn dtw_flat(a: &[f64], b: &[f64], dim: usize) -> f64 {
    assert!(
        dim > 0 && a.chunks_exact(dim).remainder().is_empty() && b.chunks_exact(dim).remainder().is_empty(),
        "sequences of {dim}-vectors"
    );
    let (n, m) = (a.len() / dim, b.len() / dim);
    if n == 0 || m == 0 {
        return f64::INFINITY;
    }
    let dist = |i: usize, j: usize| {
        let (x, y) = (&a[i * dim..(i + 1) * dim], &b[j * dim..(j + 1) * dim]);
        x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt()
    };
    let mut prev = vec![0.0; m];
    let mut cur = vec![0.0; m];
    prev[0] = dist(0, 0);
    for j in 1..m {
        prev[j] = prev[j - 1] + dist(0, j);
    }
    for i in 1..n {
        cur[0] = prev[0] + dist(i, 0);
        for j in 1..m {
            cur[j] = dist(i, j) + prev[j].min(cur[j - 1]).min(prev[j - 1]);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// DTW between two planar paths (see [`dtw_flat`]).
pub fn dtw(a: &[DVec2], b: &[DVec2]) -> f64 {
    let fa: Vec<f64> = a.iter().flat_map(|p| [p.x, p.y]).collect();
    let fb: Vec<f64> = b.iter().flat_map(|p| [p.x, p.y]).collect();
    dtw_flat(&fa, &fb, 2)
}

/// Distance of each of `points` to the polyline `path` (to the nearest point of its
/// segments: perpendicular where the foot falls on a segment, else to the nearer end). The
/// band and coverage of ch. 3.2.3 use it. Infinite for an empty `path`.
pub fn distance_to_polyline(points: &[DVec2], path: &[DVec2]) -> Vec<f64> {
    points
        .iter()
        .map(|&p| {
            if path.len() == 1 {
                return (p - path[0]).length();
            }
            let mut best = f64::INFINITY;
            for w in path.windows(2) {
                let (a, ab) = (w[0], w[1] - w[0]);
                let l2 = ab.length_squared();
                let s = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                best = best.min((p - (a + ab * s)).length_squared());
            }
            best.sqrt()
        })
        .collect()
}

/// [`distance_to_polyline`] on flat `x, y` pairs.
pub fn distance_to_polyline_xy(points_xy: &[f64], path_xy: &[f64]) -> Vec<f64> {
    let pairs = |v: &[f64]| v.chunks_exact(2).map(|c| DVec2::new(c[0], c[1])).collect::<Vec<_>>();
    distance_to_polyline(&pairs(points_xy), &pairs(path_xy))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_are_unique() {
        let all = OfflinePolicy::all();
        assert_eq!(all.len(), 36);
        let mut names: Vec<String> = all.iter().map(|p| p.name()).collect();
        for (p, n) in all.iter().zip(&names) {
            assert_eq!(n.parse::<OfflinePolicy>().unwrap(), *p);
        }
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 36);
        assert!("successive-closest-sideways".parse::<OfflinePolicy>().is_err());
    }

    #[test]
    fn dtw_of_parallel_lines_is_the_sum_of_offsets() {
        let a: Vec<DVec2> = (0..100).map(|i| DVec2::new(i as f64, 0.0)).collect();
        let b: Vec<DVec2> = a.iter().map(|p| *p + DVec2::new(0.0, 5.0)).collect();
        assert!((dtw(&a, &b) - 500.0).abs() < 1e-9);
        assert_eq!(dtw(&a, &a), 0.0);
        assert!(dtw(&a, &[]).is_infinite());
    }

    #[test]
    fn distance_to_polyline_is_perpendicular_or_to_the_ends() {
        let path = [DVec2::new(0.0, 0.0), DVec2::new(10.0, 0.0), DVec2::new(10.0, 10.0)];
        let pts = [DVec2::new(5.0, 3.0), DVec2::new(-4.0, 3.0), DVec2::new(12.0, 5.0), DVec2::new(10.0, 0.0)];
        let d = distance_to_polyline(&pts, &path);
        assert_eq!(d, vec![3.0, 5.0, 2.0, 0.0]);
        assert!(distance_to_polyline(&pts, &[]).iter().all(|x| x.is_infinite()));
    }
}
