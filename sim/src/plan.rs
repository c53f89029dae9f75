//! `plan`: a planning target selector (issue 16). At a decision it tries every candidate
//! TA on a copy of the field — this herder committed to the candidate until it is done,
//! then SCA; every other herder SCA — runs the copy to the end of the trial (or a
//! horizon) and picks the candidate that finishes soonest.
//!
//! Pure and deterministic like the rest of `sim`: a rollout is an ordinary [`World`]
//! built from the [`Scene`]. What a scene does not show (the other herders' current
//! targets and heading rates) the rollout assumes: SCA choosing afresh, rates zero.
//! Replanning happens when the herder has no target and every `replan_s` otherwise
//! (keep is the default: a switch needs a gain of `switch_gain_s`).

use crate::params::ModelParams;
use crate::selection::{Heuristic, PolicyKind, Scene, TargetSelector};
use crate::world::{Controller, HerderSetup, Outcome, TrialSetup, World};
use serde::{Deserialize, Serialize};

/// How `plan` plans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanParams {
    /// A rollout stops after this much simulated time, s; unfinished rollouts are
    /// ranked by TAs contained, then by the TAs' summed distance from the CZ.
    pub horizon_s: f64,
    /// With a target, look again this often, s (simulated time).
    pub replan_s: f64,
    /// Switch from the current target only for a rollout this much faster, s.
    pub switch_gain_s: f64,
    /// Targets planned ahead: 1 tries every candidate, then SCA; 2 every ordered pair of
    /// candidates (the first is taken), then SCA.
    pub depth: usize,
    /// How the other herders are modelled when the shared-target rule takes their TA
    /// away: true, they choose afresh (heuristic AAs do); false, they take it again
    /// (planning herders do: self-play of `plan`).
    pub others_yield: bool,
    /// Besides every candidate TA, roll out SCA itself for this herder (its choices from
    /// now on, switches included). When that rollout is the fastest, the herder follows
    /// SCA until the next plan (asking it at every decision tick) instead of committing
    /// to one TA; so a plan is never worse than SCA by its own rollouts.
    pub follow_sca: bool,
    /// Rollouts per candidate, their scores averaged: with `rollout_noise` a candidate is
    /// judged by how it does over several nearby futures instead of the one exact future
    /// (a teacher whose choices a learner, which does not see that future, can follow).
    pub samples: usize,
    /// The TAs' velocity noise in the rollouts (the world's `ta_noise`, m/s per sqrt(s));
    /// 0: rollouts are the exact future. Rollout `k` of a plan at tick `t` draws from a
    /// seed made of `t` and `k`, so plans stay deterministic.
    pub rollout_noise: f64,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            horizon_s: 150.0,
            replan_s: 2.0,
            switch_gain_s: 1.0,
            depth: 1,
            others_yield: true,
            follow_sca: true,
            samples: 1,
            rollout_noise: 0.0,
        }
    }
}

/// Drives one slot of a rollout: each planned TA in turn until it is contained (or
/// settling, when the rules release settling TAs), then SCA.
struct Committed {
    /// Still to chase, in order (the next one last).
    plan: Vec<usize>,
    then: Heuristic,
    /// What the last decision returned.
    last: Option<usize>,
    /// Whether a target taken away ends the plan: for the others as
    /// [`PlanParams::others_yield`] says; never for the planning herder itself, which in
    /// the world replans at once and (its rollouts unchanged) takes the same TA again.
    yields: bool,
}

impl Committed {
    fn done(&self, scene: &Scene, t: usize) -> bool {
        let ta = &scene.targets[t];
        ta.contained || (self.then.skip_settling && ta.settling)
    }
}

impl TargetSelector for Committed {
    fn name(&self) -> String {
        "plan-rollout".into()
    }
    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        // Asked afresh while the last choice is still to herd: the world took it away
        // (the shared-target rule: another AA chases it from closer). A heuristic herder
        // chooses again, so its plan is over and SCA goes on from here.
        if self.yields && current.is_none() && self.last.is_some_and(|t| !self.done(scene, t)) {
            self.plan.clear();
        }
        while let Some(&t) = self.plan.last() {
            if !self.done(scene, t) {
                self.last = Some(t);
                return Some(t);
            }
            self.plan.pop();
        }
        self.last = self.then.choose(scene, current);
        self.last
    }
}

/// The planning selector.
pub struct Planner {
    model: ModelParams,
    params: PlanParams,
    /// Tick of the last plan.
    last_plan: Option<u64>,
    /// Rollouts run so far (cost accounting).
    rollouts: u64,
    /// SCA for this herder: the `follow_sca` option, and what the herder does between
    /// plans while the last plan chose it.
    sca: Heuristic,
    /// The last plan chose to follow SCA.
    following_sca: bool,
}

/// How a rollout ended, comparable: smaller is better.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
struct Score {
    /// Simulated seconds to the end (the horizon when unfinished).
    time_s: f64,
    /// TAs not contained at the end (0 when finished).
    open: f64,
    /// Their summed distance from the CZ, m.
    spread: f64,
}

impl Score {
    fn min_by(self, other: Score) -> Score {
        if other < self { other } else { self }
    }
}

impl Planner {
    /// A planner whose rollouts run under `model` (the rules of the trial it plays).
    pub fn new(model: ModelParams, params: PlanParams) -> Self {
        let sca = Heuristic::new(PolicyKind::Sca, &model.selection);
        Self { model, params, last_plan: None, rollouts: 0, sca, following_sca: false }
    }

    /// Whether the last plan chose to follow SCA (until the next plan).
    pub fn follows_sca(&self) -> bool {
        self.following_sca
    }

    /// Sets whether the herder follows SCA now (what a plan compares against when it
    /// weighs going on as now): a caller that uses one planner for several herders, or
    /// whose herder keeps its target between plans whatever the planner says (a learner
    /// distilling it), sets it before each plan.
    pub fn set_follows_sca(&mut self, on: bool) {
        self.following_sca = on;
    }

    /// A decision between plans: SCA's choice while the last plan follows SCA, otherwise
    /// the current target kept.
    pub fn between(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        if self.following_sca { self.sca.choose(scene, current) } else { current }
    }

    /// Rollouts run so far.
    pub fn rollouts(&self) -> u64 {
        self.rollouts
    }

    /// [`PlanParams::samples`] rollouts of `candidate`, their scores averaged.
    fn rollout(&mut self, scene: &Scene, candidate: &[usize]) -> Score {
        let n = self.params.samples.max(1);
        let mut sum = Score { time_s: 0.0, open: 0.0, spread: 0.0 };
        for k in 0..n {
            let s = self.rollout_once(scene, candidate, k as u64);
            sum = Score { time_s: sum.time_s + s.time_s, open: sum.open + s.open, spread: sum.spread + s.spread };
        }
        let n = n as f64;
        Score { time_s: sum.time_s / n, open: sum.open / n, spread: sum.spread / n }
    }

    /// One rollout: this herder chases `candidate`'s TAs in turn, then SCA (an empty
    /// `candidate`: SCA from now on, from its current target); `k` picks the noise.
    fn rollout_once(&mut self, scene: &Scene, candidate: &[usize], k: u64) -> Score {
        self.rollouts += 1;
        let sel = &self.model.selection;
        // A scene with the controllers is rolled out from the world's full state; one
        // without them from positions and velocities (heading rates zero, clocks fresh).
        let full = scene.controllers.len() == scene.herders.len();
        let herders = scene
            .herders
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let sca = Heuristic::new(PolicyKind::Sca, sel);
                let known = full && scene.controllers[i].is_some();
                let plain_sca = if i == scene.me { candidate.is_empty() } else { known && self.params.others_yield };
                let selector: Box<dyn TargetSelector> = if plain_sca {
                    // A heuristic AA as the world runs it (or me following SCA): SCA from
                    // its own controller's target, the shared-target rule and all.
                    Box::new(sca)
                } else {
                    // Me: the candidate; the others: what they chase now (as far as the
                    // scene says), then SCA.
                    let plan = if i == scene.me {
                        candidate.iter().rev().copied().collect()
                    } else {
                        scene.chasing.get(i).copied().flatten().into_iter().collect()
                    };
                    Box::new(Committed { plan, then: sca, last: None, yields: i != scene.me && self.params.others_yield })
                };
                HerderSetup {
                    pos: h.pos,
                    heading: h.heading,
                    controller: Controller::Artificial { dpmp: self.model.dpmp.clone(), selection: sel.clone(), selector },
                }
            })
            .collect();
        let targets = scene.targets.iter().map(|t| t.pos).collect();
        let mut world = self.model.world.clone();
        let mut seed = 0;
        if self.params.rollout_noise > 0.0 {
            world.ta_noise = self.params.rollout_noise;
            seed = scene.tick.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ k.wrapping_add(1).wrapping_mul(0xD1B5_4A32_D192_ED03);
        }
        let mut w = World::new(TrialSetup { herders, targets, time_limit_s: self.params.horizon_s, seed }, world);
        if full {
            w.resume_from(scene);
        } else {
            for (i, t) in scene.targets.iter().enumerate() {
                w.place_target(i, t.pos, t.vel);
            }
        }
        let start = w.time();
        let outcome = loop {
            if let Some(o) = w.step() {
                break o;
            }
            w.drain_events().for_each(drop);
        };
        let open: Vec<_> = w.targets().iter().filter(|t| !t.contained).collect();
        let time_s = w.time() - start;
        match outcome {
            Outcome::Contained => Score { time_s, open: 0.0, spread: 0.0 },
            Outcome::Timeout => Score { time_s, open: open.len() as f64, spread: open.iter().map(|t| t.pos.length()).sum() },
        }
    }
}

impl Planner {
    /// Whether a decision at `tick` with target `current` would plan (no target, or
    /// `replan_s` since the last plan); otherwise `choose` decides by [`Planner::between`].
    pub fn due(&self, tick: u64, current: Option<usize>) -> bool {
        let period = (self.params.replan_s / self.model.world.dt).round() as u64;
        current.is_none() || self.last_plan.is_none_or(|t| tick >= t + period)
    }

    /// Marks a plan as started at `tick` (for `due`).
    pub fn mark(&mut self, tick: u64) {
        self.last_plan = Some(tick);
    }

    /// The settings.
    pub fn params(&self) -> &PlanParams {
        &self.params
    }

    /// Plans now, whatever the timer says: every candidate rolled out, the fastest taken
    /// (the current target kept unless another is `switch_gain_s` faster).
    pub fn plan(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        self.plan_with_costs(scene, current).0
    }

    /// [`Planner::plan`], and what each candidate TA cost in its rollout, s: the simulated
    /// time to the end (unfinished at the horizon: + [`OPEN_COST_S`] per TA left open),
    /// plus `switch_gain_s` for every candidate but the current target (the keep rule as
    /// a cost). The pick is, up to ties, a cheapest candidate; the costs are what a
    /// learner distilling `plan` is taught with (issue 16).
    pub fn plan_with_costs(&mut self, scene: &Scene, current: Option<usize>) -> (Option<usize>, Vec<(usize, f64)>) {
        let skip_settling = self.model.selection.release_settling;
        let candidates: Vec<usize> = scene.uncontained().filter(|&t| !(skip_settling && scene.targets[t].settling)).collect();
        if candidates.is_empty() {
            return (None, Vec::new());
        }
        let mut best: Option<(usize, Score)> = None;
        let mut keep: Option<Score> = None;
        let mut costs = Vec::with_capacity(candidates.len());
        let keeping = current.is_some_and(|c| candidates.contains(&c));
        for &c in &candidates {
            let mut s = self.rollout(scene, &[c]);
            if self.params.depth >= 2 {
                for &d in candidates.iter().filter(|&&d| d != c) {
                    s = s.min_by(self.rollout(scene, &[c, d]));
                }
            }
            let switch = if keeping && Some(c) != current { self.params.switch_gain_s } else { 0.0 };
            costs.push((c, s.time_s + OPEN_COST_S * s.open + switch));
            if Some(c) == current {
                keep = Some(s);
            }
            if best.is_none_or(|(_, b)| s < b) {
                best = Some((c, s));
            }
        }
        let (pick, score) = best.expect("a candidate");
        // SCA itself as one more option: its choice now, and SCA's from then on.
        let sca = self.params.follow_sca.then(|| {
            let s = self.rollout(scene, &[]);
            (self.sca.choose(scene, current), s)
        });
        // What going on as now costs: SCA while following it, else the current target.
        let now = if self.following_sca { sca.map(|(_, s)| s).or(keep) } else { keep };
        let sca_best = sca.filter(|&(_, s)| s < score);
        let best_score = sca_best.map_or(score, |(_, s)| s);
        // Keep is the default: change only for a clear gain.
        let stay = current.is_some()
            && now.is_some_and(|k| k.open == best_score.open && k.time_s - best_score.time_s < self.params.switch_gain_s);
        let choice = if stay {
            if self.following_sca { sca.and_then(|(t, _)| t) } else { current }
        } else if let Some((t, _)) = sca_best {
            self.following_sca = true;
            t
        } else {
            self.following_sca = false;
            Some(pick)
        };
        if let Some((Some(t), s)) = sca {
            // SCA's choice costs at most what following SCA costs.
            let switch = if keeping && Some(t) != current { self.params.switch_gain_s } else { 0.0 };
            if let Some(c) = costs.iter_mut().find(|(c, _)| *c == t) {
                c.1 = c.1.min(s.time_s + OPEN_COST_S * s.open + switch);
            }
        }
        (choice.or(Some(pick)), costs)
    }
}

/// The cost of a TA still open when a rollout reaches its horizon, s (in
/// [`Planner::plan_with_costs`]).
pub const OPEN_COST_S: f64 = 60.0;

impl TargetSelector for Planner {
    fn guarded(&self) -> bool {
        true
    }

    fn name(&self) -> String {
        "plan".into()
    }

    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        if !self.due(scene.tick, current) {
            return self.between(scene, current);
        }
        self.mark(scene.tick);
        self.plan(scene, current)
    }
}
