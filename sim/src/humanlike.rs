//! The human-like herder (issue 30): a stand-in for the thesis' participants, so the
//! learned co-herders can be compared beside something that plays as people did, not only
//! beside SCA.
//!
//! It is the artificial herder of ch. 4 with three human traits:
//! - **Its target choices are the humans' mix of table 5.1.** Each trial it draws one rule
//!   with the shares the thesis' participants' selection orders were classified into
//!   (mutually exclusive, 378 trials: SCA 78.8 %, furthest from the CZ 6.3 %, successive
//!   closest angle 4.0 %, "other" 2.6 %, ... [`TABLE_5_1`]), and chooses by it all trial.
//!   "Other" (orders no policy predicted) chooses an open TA at random at each new choice.
//!   Rules keep the thesis' co-herder rule (only TAs at least as close to it as to the other
//!   herder), like every policy of table 5.1 (`offline::Chooser`).
//! - **A reaction delay** (`reaction_s`): a new choice is acted on only once the decisions
//!   have wanted it for that long; at the start it stands until then too.
//! - **Heading noise** (`heading_noise`, `DpmpParams::heading_noise`): the heading rate's
//!   equation gets white noise, so no two plays walk the same path.
//!
//! Its navigation is the DPMP model with the ch. 4.1.4 parameters (the trial's own, as every
//! AA's), its decisions come at the table 6.1 clock (0.25 s, 1 s after a release), and it
//! keeps its target until it is contained (or settling, under the profile that releases
//! those), as the heuristic AAs do (a collinear rule re-checked at each decision, as
//! the online SCA: with no delay and no noise its SCA rule is the SCA AA).
//!
//! **[decision]** Timing of the rules online: "initial" rules choose from the trial's start
//! state (the herders' start positions, the TAs' starts), "successive" and "dynamic" ones
//! from the state when the choice is made, as the online SCA does (SPEC §5.1).
//!
//! Deterministic: the rule, the random choices and the heading noise come from the trial's
//! seed and slot (`selector_seed`, `World`'s `slot_seed`).

use crate::offline::{Chooser, OfflinePolicy, Timing};
use crate::params::{DpmpParams, SelectionParams};
use crate::selection::{Scene, TargetSelector};
use crate::world::slot_seed;
use glam::DVec2;
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Table 5.1, mutually exclusive column: each rule the participants' selection orders were
/// assigned to and how many of the 378 trials (21 participants x 18 trials) it took. The
/// rules with no trial of their own are left out. Names are `offline`'s, or `other`.
pub const TABLE_5_1: [(&str, u32); 10] = [
    ("successive-collinear-closest-angle", 298),
    ("initial-furthest-cz", 24),
    ("successive-closest-angle", 15),
    ("other", 10),
    ("successive-furthest-distance", 10),
    ("dynamic-collinear-closest-angle", 8),
    ("initial-furthest-distance", 6),
    ("initial-closest-distance", 4),
    ("initial-closest-cz", 2),
    ("dynamic-collinear-closest-distance", 1),
];

/// A target-choice rule of the human-like herder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Rule {
    /// One of the 36 policies of table 5.1 (`offline`), applied online.
    Policy(OfflinePolicy),
    /// An open TA at random at each new choice (table 5.1's "other").
    Other,
}

impl Rule {
    /// `offline`'s name, or `other`.
    pub fn name(&self) -> String {
        match self {
            Rule::Policy(p) => p.name(),
            Rule::Other => "other".into(),
        }
    }
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// A rule name that is neither `other` nor one of the 36 (`sca` is accepted for SCA).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown human-like rule `{0}`: expected `other`, `sca` or an offline policy such as successive-collinear-closest-angle")]
pub struct UnknownRule(pub String);

impl FromStr for Rule {
    type Err = UnknownRule;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "other" => Ok(Rule::Other),
            "sca" => Ok(Rule::Policy("successive-collinear-closest-angle".parse().expect("SCA is one of the 36"))),
            name => name.parse().map(Rule::Policy).map_err(|_| UnknownRule(s.to_string())),
        }
    }
}

/// The human-like herder's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HumanLikeParams {
    /// A new choice is acted on once wanted this long, s (and it stands this long at the
    /// start). About a choice reaction time. **[decision]**
    pub reaction_s: f64,
    /// `DpmpParams::heading_noise` of its navigation, rad s^-1.5. With the damping `b` of
    /// 3.5 s^-1 the heading rate wanders with an SD of `heading_noise / sqrt(2 b)`, 0.38
    /// rad/s at the default. **[decision]**
    pub heading_noise: f64,
    /// Its choice rules (names as [`Rule`] parses them) and their weights: one is drawn
    /// per trial. Default: [`TABLE_5_1`]. A fixed rule: one entry.
    pub rules: Vec<(String, f64)>,
}

impl Default for HumanLikeParams {
    fn default() -> Self {
        Self { reaction_s: 0.25, heading_noise: 1.0, rules: TABLE_5_1.iter().map(|&(n, c)| (n.to_string(), c as f64)).collect() }
    }
}

impl HumanLikeParams {
    /// The same settings with one fixed rule.
    pub fn with_rule(mut self, rule: Rule) -> Self {
        self.rules = vec![(rule.name(), 1.0)];
        self
    }

    /// The rules, parsed, with their weights; an error names a bad entry.
    pub fn parsed_rules(&self) -> Result<Vec<(Rule, f64)>, String> {
        if self.rules.is_empty() {
            return Err("the human-like herder needs at least one rule".into());
        }
        let rules = self
            .rules
            .iter()
            .map(|(n, w)| {
                let rule = n.parse::<Rule>().map_err(|e| e.to_string())?;
                if !(w.is_finite() && *w >= 0.0) {
                    return Err(format!("rule `{n}`: weight {w} is not a finite number >= 0"));
                }
                Ok((rule, *w))
            })
            .collect::<Result<Vec<_>, String>>()?;
        if rules.iter().map(|r| r.1).sum::<f64>() <= 0.0 {
            return Err("the human-like herder's rule weights sum to 0".into());
        }
        if !(self.reaction_s.is_finite() && (0.0..=10.0).contains(&self.reaction_s)) {
            return Err(format!("reaction_s {} is not within 0..10 s", self.reaction_s));
        }
        if !(self.heading_noise.is_finite() && (0.0..=20.0).contains(&self.heading_noise)) {
            return Err(format!("heading_noise {} is not within 0..20", self.heading_noise));
        }
        Ok(rules)
    }

    /// Its navigation: the trial's DPMP parameters with its heading noise.
    pub fn dpmp(&self, trial: &DpmpParams) -> DpmpParams {
        DpmpParams { heading_noise: self.heading_noise, ..trial.clone() }
    }
}

/// The seed of the human-like selector in slot `slot` of trial `trial_id`, in a run seeded
/// with `seed`: each trial and slot draws its own rule.
pub fn selector_seed(seed: u64, trial_id: u32, slot: usize) -> u64 {
    slot_seed(slot_seed(seed, (1 << 32) | trial_id as u64), slot as u64)
}

/// The start state an "initial" rule chooses from.
#[derive(Clone, Debug)]
struct Start {
    me: DVec2,
    others: Vec<DVec2>,
    targets: Vec<DVec2>,
}

/// The human-like herder's target selection, as a [`TargetSelector`].
#[derive(Clone, Debug)]
pub struct HumanLike {
    rule: Rule,
    rng: Pcg64Mcg,
    reaction_ticks: u64,
    collinear_deg: f64,
    collinear_own_only: bool,
    skip_settling: bool,
    start: Option<Start>,
    /// A choice not yet acted on, and the tick from which it is.
    pending: Option<(Option<usize>, u64)>,
}

impl HumanLike {
    /// A selector for one trial: draws its rule from `params.rules` with `seed`.
    /// `selection` gives the collinear threshold and whether settling TAs count as done;
    /// `dt` the tick.
    pub fn new(params: &HumanLikeParams, selection: &SelectionParams, dt: f64, seed: u64) -> Result<Self, String> {
        let rules = params.parsed_rules()?;
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let total: f64 = rules.iter().map(|r| r.1).sum();
        let mut u = unit(&mut rng) * total;
        let mut rule = rules[rules.len() - 1].0;
        for (r, w) in &rules {
            if u < *w {
                rule = *r;
                break;
            }
            u -= w;
        }
        Ok(Self {
            rule,
            rng,
            reaction_ticks: (params.reaction_s / dt).round() as u64,
            collinear_deg: selection.collinear_deg,
            collinear_own_only: selection.collinear_own_only,
            skip_settling: selection.release_settling,
            start: None,
            pending: None,
        })
    }

    /// The rule drawn for this trial.
    pub fn rule(&self) -> Rule {
        self.rule
    }

    /// The TAs still to herd: not contained (nor settling, when those count as done).
    fn open(&self, scene: &Scene) -> Vec<usize> {
        scene.uncontained().filter(|&t| !(self.skip_settling && scene.targets[t].settling)).collect()
    }

    /// What the rule wants now: with no current target a fresh choice; with one, that
    /// target, or (a successive or dynamic collinear rule, as the online SCA) the TA
    /// furthest from the CZ among those collinear with it.
    fn want(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        let open = self.open(scene);
        let rule = match self.rule {
            Rule::Policy(p) => p,
            Rule::Other if current.is_some() => return current,
            Rule::Other if open.is_empty() => return None,
            Rule::Other => return Some(open[(unit(&mut self.rng) * open.len() as f64) as usize % open.len()]),
        };
        let live;
        let state = match (rule.timing, &self.start) {
            (Timing::Initial, Some(s)) => s,
            _ => {
                live = start_of(scene);
                &live
            }
        };
        let chooser = Chooser {
            me: state.me,
            others: &state.others,
            cz_radius: scene.cz_radius,
            collinear_deg: self.collinear_deg,
            collinear_own_only: self.collinear_own_only,
        };
        let pos = |t: usize| state.targets[t];
        match current {
            None => chooser.pick(rule, pos, &open),
            Some(c) if rule.timing == Timing::Initial => Some(c),
            Some(c) => Some(chooser.regroup(rule, c, pos, &open)),
        }
    }
}

fn start_of(scene: &Scene) -> Start {
    Start {
        me: scene.herders[scene.me].pos,
        others: scene.herders.iter().enumerate().filter(|(i, _)| *i != scene.me).map(|(_, h)| h.pos).collect(),
        targets: scene.targets.iter().map(|t| t.pos).collect(),
    }
}

/// A uniform draw in [0, 1).
fn unit(rng: &mut Pcg64Mcg) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

impl TargetSelector for HumanLike {
    fn name(&self) -> String {
        format!("humanlike:{}", self.rule)
    }

    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        if self.start.is_none() {
            self.start = Some(start_of(scene));
        }
        let want = self.want(scene, current);
        if want == current {
            self.pending = None;
            return current;
        }
        let due = match self.pending {
            Some((p, due)) if p == want => due,
            _ => {
                let due = scene.tick + self.reaction_ticks;
                self.pending = Some((want, due));
                due
            }
        };
        if scene.tick >= due {
            self.pending = None;
            want
        } else {
            current
        }
    }
}
