//! The v2 training environment (issue 16): like [`crate::env::VecEnv`] many worlds
//! stepped in one call, but a learned herder decides at *events* only
//! ([`v2::EventClock`]: no target, an escape, the periodic "keep or switch" check, every
//! 2 s unless [`EventEnv::with_period`] says otherwise) and keeps
//! its target at every other 0.25 s decision tick, exactly as a `corral-obs-v2` model
//! does in the server ([`crate::onnx::OnnxSelector`]). One environment step runs every
//! world to the next event of any of its learned herders.
//!
//! - Time: each step reports the simulated seconds it covered (`dt_s`), so a trainer
//!   discounts per second (`gamma ** dt_s`).
//! - Reward ([`TimeReward`]): `per_second * dt_s` (by default -1/60 per simulated
//!   second, so a trial's return is minus its length in minutes) plus shaping per
//!   containment and escape (divided by the number of TAs); shared by the team.
//! - Rows: as in `VecEnv`, agent `i` of world `w` is row `w * agents_per_world + i`, and a
//!   world resets itself when its episode ends. Not every row decides at every step:
//!   `deciding[row]` says whose action the next step uses (the others' are ignored, and
//!   their rewards and `dt_s` accumulate until their own next decision).
//! - The world asks its herders in slot order within a tick, and a herder sees the
//!   targets the herders before it chose *in that tick* (`Scene::chasing`, the
//!   shared-target rule). So that the observation here is the one the world gives the
//!   selector, a tick is played out herder by herder: when two learned herders of one
//!   world both decide in a tick, the second is asked in a second step (of 0 s) after the
//!   first one's answer; a heuristic partner's choice in that tick is computed as the
//!   world will make it.
//! - Teachers: [`EventEnv::teacher_actions`] gives SCA's or `plan`'s choice for every
//!   deciding row on the very scene it sees (DAgger labels).

use crate::conditions::TrialCondition;
use crate::env::{EnvConfig, EnvError, Episode, Mode};
use crate::headless::{Slot as HeadlessSlot, world_of_slots};
use crate::humanlike::{HumanLike, HumanLikeParams};
use crate::observation::{self, ActionMask, N_ACTIONS, v2};
use crate::plan::{PlanParams, Planner};
use crate::selection::{Heuristic, PolicyKind, Scene, TargetSelector};
use crate::world::{Event, Outcome, World};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The reward of the v2 problem: in time, with shaping.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeReward {
    /// Per simulated second (negative: time costs).
    pub per_second: f64,
    /// When a TA becomes contained, divided by the number of TAs.
    pub contained: f64,
    /// When a contained TA escapes, divided by the number of TAs.
    pub escaped: f64,
}

impl Default for TimeReward {
    fn default() -> Self {
        Self { per_second: -1.0 / 60.0, contained: 0.1, escaped: -0.2 }
    }
}

/// Who labels the states (DAgger).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Teacher {
    /// The SCA heuristic.
    Sca,
    /// The planning co-herder `plan` ([`Planner::plan`], default settings; in self-play
    /// its partner is modelled as a planner too: `others_yield` false).
    Plan,
}

const KEEP: usize = usize::MAX;
const NOTHING: usize = usize::MAX - 1;

/// A learned herder's selector inside the world: the answer set from outside for this
/// tick, else keep.
struct Gated(Arc<AtomicUsize>);

impl TargetSelector for Gated {
    fn name(&self) -> String {
        "learned-v2".into()
    }
    fn choose(&mut self, _scene: &Scene, current: Option<usize>) -> Option<usize> {
        match self.0.swap(KEEP, Ordering::Relaxed) {
            KEEP => current,
            NOTHING => None,
            t => Some(t),
        }
    }
}

struct Agent {
    herder: usize,
    answer: Arc<AtomicUsize>,
    clock: v2::EventClock,
    /// Asked now, and why.
    reason: Option<v2::Reason>,
    /// The scene's `chasing` and the current target it was asked with.
    chasing: Vec<Option<usize>>,
    current: Option<usize>,
    slots: v2::Slots,
    obs: v2::Observation,
    mask: ActionMask,
    decisions: u64,
}

/// The copy of a learned herder's partner `process` asks (the world holds the other).
enum Partner {
    Heuristic(Heuristic),
    HumanLike(HumanLike),
}

impl Partner {
    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        match self {
            Partner::Heuristic(h) => h.choose(scene, current),
            Partner::HumanLike(h) => h.choose(scene, current),
        }
    }
}

/// A tick being played out herder by herder.
struct TickState {
    /// Next herder to process.
    cursor: usize,
    /// Every herder's target as the world will hold it at the cursor's turn.
    targets: Vec<Option<usize>>,
}

struct Slot {
    world: World,
    agents: Vec<Agent>,
    /// The partner beside a learned herder and its herder index.
    partner: Option<(usize, Partner)>,
    tick: Option<TickState>,
    ret: f64,
    rng: Pcg64Mcg,
    /// The episode's condition row index and world seed.
    setup: (usize, u64),
}

/// What one [`EventEnv::step`] returns, one row per agent.
#[derive(Clone, Debug, Default)]
pub struct EventStepOut {
    /// Observations (a row not deciding holds its last one).
    pub obs: Vec<v2::Observation>,
    /// Allowed actions for `obs`.
    pub masks: Vec<ActionMask>,
    /// Whose action the next step uses.
    pub deciding: Vec<bool>,
    /// Reward over this step (the team's).
    pub rewards: Vec<f32>,
    /// Simulated seconds this step covered.
    pub dt_s: Vec<f32>,
    /// The episode ended with every TA contained.
    pub terminated: Vec<bool>,
    /// The episode hit the time limit.
    pub truncated: Vec<bool>,
    /// For ended episodes: the last observation.
    pub final_obs: Vec<Option<v2::Observation>>,
    /// Episodes that ended in this step (`steps`: decisions of the first agent).
    pub episodes: Vec<Episode>,
}

/// Many worlds with event-driven learned herders.
pub struct EventEnv {
    config: EnvConfig,
    reward: TimeReward,
    slots: Vec<Slot>,
    per_world: usize,
    sca: Heuristic,
    planner: Planner,
    /// The learned herders' "keep or switch" period, s.
    period_s: f64,
}

impl EventEnv {
    /// `n_worlds` worlds, each at the first decision of its first episode; the learned
    /// herders check every [`v2::DECISION_PERIOD_S`].
    pub fn new(config: EnvConfig, reward: TimeReward, n_worlds: usize) -> Result<Self, EnvError> {
        Self::with_period(config, reward, n_worlds, v2::DECISION_PERIOD_S)
    }

    /// [`EventEnv::new`] with the learned herders' "keep or switch" check every
    /// `period_s` s (a model trained here runs with that period in its card); refused
    /// outside [`v2::check_period`]'s bounds.
    pub fn with_period(mut config: EnvConfig, reward: TimeReward, n_worlds: usize, period_s: f64) -> Result<Self, EnvError> {
        let period_s = v2::check_period(period_s).map_err(EnvError::BadPeriod)?;
        if n_worlds == 0 {
            return Err(EnvError::NoWorlds);
        }
        let total = config.conditions.len();
        config.conditions.retain(|c| c.herders.len() == 2 && (1..=observation::MAX_TARGETS).contains(&c.targets.len()));
        if config.conditions.is_empty() {
            return Err(EnvError::NoConditions(total));
        }
        let per_world = config.mode.learned_per_world();
        let sca = Heuristic::new(PolicyKind::Sca, &config.selection);
        // The teacher's model of the partner: SCA beside a heuristic (and beside the
        // human-like herder, whose rule is SCA's in four trials of five), a planner like
        // itself in self-play (it keeps a TA the shared-target rule takes away).
        let others_yield = config.mode != Mode::SelfPlay;
        let planner = Planner::new(config.model(), PlanParams { others_yield, ..PlanParams::default() });
        let mut env = Self { slots: Vec::with_capacity(n_worlds), config, reward, per_world, sca, planner, period_s };
        for w in 0..n_worlds {
            let rng = Pcg64Mcg::seed_from_u64(env.config.seed ^ (w as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let slot = env.new_episode(rng);
            env.slots.push(slot);
            env.advance(w);
        }
        Ok(env)
    }

    /// `plan`'s settings as the teacher ([`Teacher::Plan`]); `others_yield` stays the
    /// mode's (SCA beside a heuristic, a planner like itself in self-play).
    pub fn set_teacher_plan(&mut self, params: PlanParams) {
        let others_yield = self.config.mode != Mode::SelfPlay;
        self.planner = Planner::new(self.config.model(), PlanParams { others_yield, ..params });
    }

    /// The teacher's `plan` settings.
    pub fn teacher_plan(&self) -> &PlanParams {
        self.planner.params()
    }

    /// The learned herders' "keep or switch" period, s.
    pub fn decision_period_s(&self) -> f64 {
        self.period_s
    }

    /// Learned agents per world.
    pub fn agents_per_world(&self) -> usize {
        self.per_world
    }

    /// Rows of every array.
    pub fn n_agents(&self) -> usize {
        self.slots.len() * self.per_world
    }

    /// Worlds.
    pub fn n_worlds(&self) -> usize {
        self.slots.len()
    }

    /// The world behind index `w`.
    pub fn world(&self, w: usize) -> &World {
        &self.slots[w].world
    }

    /// How world `w`'s episode was built: the condition row (index into the usable
    /// rows), the world seed and the learned herders' slots (to replay it elsewhere).
    pub fn episode_setup(&self, w: usize) -> (usize, u64, Vec<usize>) {
        let s = &self.slots[w];
        (s.setup.0, s.setup.1, s.agents.iter().map(|a| a.herder).collect())
    }

    fn new_episode(&self, mut rng: Pcg64Mcg) -> Slot {
        let c = &self.config;
        let row = (rng.next_u64() % c.conditions.len() as u64) as usize;
        let cond: &TrialCondition = &c.conditions[row];
        let world_seed = rng.next_u64();
        let dt = c.world.dt;
        let mut agents = Vec::new();
        let mut gated = |h: usize| -> Box<dyn TargetSelector> {
            let a = Arc::new(AtomicUsize::new(KEEP));
            agents.push(Agent {
                herder: h,
                answer: a.clone(),
                clock: v2::EventClock::with_period(dt, self.period_s),
                reason: None,
                chasing: Vec::new(),
                current: None,
                slots: [None; observation::MAX_TARGETS],
                obs: [0.0; v2::OBS_DIM],
                mask: [true, false, false, false, false, false],
                decisions: 0,
            });
            Box::new(Gated(a))
        };
        let mut partner = None;
        let model = c.model();
        let slots: Vec<HeadlessSlot> = match c.mode {
            Mode::SelfPlay => vec![gated(0).into(), gated(1).into()],
            Mode::HumanSensitive { .. } | Mode::HumanLike => {
                let at = if rng.next_u64() & 1 == 0 { 1 } else { 0 };
                // The world runs one copy; `process` another, asked the same at the same
                // ticks, to know the partner's choice before the learned herder decides.
                let (mirror, slot) = match c.mode {
                    Mode::HumanSensitive { partner: kind } => {
                        let h = Heuristic::new(kind, &c.selection);
                        (Partner::Heuristic(h.clone()), HeadlessSlot::from(Box::new(h) as Box<dyn TargetSelector>))
                    }
                    _ => {
                        let p = HumanLikeParams::default();
                        let h = HumanLike::new(&p, &c.selection, dt, rng.next_u64())
                            .expect("the default human-like settings are valid");
                        let dpmp = p.dpmp(&model.dpmp_for(cond.dpmp.as_ref()));
                        (Partner::HumanLike(h.clone()), HeadlessSlot { selector: Box::new(h), dpmp: Some(dpmp) })
                    }
                };
                partner = Some((at, mirror));
                if at == 1 { vec![gated(0).into(), slot] } else { vec![slot, gated(1).into()] }
            }
        };
        let mut world = world_of_slots(cond, slots, &model, c.time_limit_s, world_seed);
        world.release_targets();
        let tick = Some(TickState::new(&world));
        Slot { world, agents, partner, tick, ret: 0.0, rng, setup: (row, world_seed) }
    }

    /// Plays the world on to the next decision of one of its learned herders, or to the
    /// end of the episode. Returns the outcome (if it ended) and the reward.
    fn advance(&mut self, w: usize) -> (Option<Outcome>, f64) {
        let r = self.reward.clone();
        let hw = self.config.world.half_width;
        let yield_shared = self.config.selection.yield_shared_target;
        let slot = &mut self.slots[w];
        let n_ta = slot.world.targets().len() as f64;
        let start = slot.world.time();
        let mut shaping = 0.0;
        loop {
            if let Some(st) = slot.tick.as_mut() {
                if process(&mut slot.world, &mut slot.agents, &mut slot.partner, st, yield_shared, hw) {
                    return (None, r.per_second * (slot.world.time() - start) + shaping);
                }
                slot.tick = None;
            }
            let outcome = slot.world.step();
            for e in slot.world.drain_events() {
                match e.event {
                    Event::Contained { .. } => shaping += r.contained / n_ta,
                    Event::Escaped { .. } => shaping += r.escaped / n_ta,
                    _ => {}
                }
            }
            if outcome.is_some() {
                return (outcome, r.per_second * (slot.world.time() - start) + shaping);
            }
            slot.world.release_targets();
            if slot.agents.iter().any(|a| slot.world.decision_due(a.herder)) {
                slot.tick = Some(TickState::new(&slot.world));
            }
        }
    }

    fn rows(&self, w: usize, out: &mut EventStepOut) {
        for a in &self.slots[w].agents {
            out.obs.push(a.obs);
            out.masks.push(a.mask);
            out.deciding.push(a.reason.is_some());
        }
    }

    /// The current observation, mask and "deciding" flag of every row.
    pub fn observe_all(&self) -> (Vec<v2::Observation>, Vec<ActionMask>, Vec<bool>) {
        let mut out = EventStepOut::default();
        for w in 0..self.slots.len() {
            self.rows(w, &mut out);
        }
        (out.obs, out.masks, out.deciding)
    }

    /// The teacher's choice for every deciding row, as an action of that row's slots (0
    /// for rows not deciding).
    pub fn teacher_actions(&mut self, teacher: Teacher) -> Vec<usize> {
        self.teacher_labels(teacher).0
    }

    /// [`EventEnv::teacher_actions`], and per agent what each action costs by the
    /// teacher, s: `plan`'s rollout cost of the action's TA
    /// ([`Planner::plan_with_costs`]; an allowed action `plan` did not roll out costs
    /// the dearest rollout + 10 s); SCA's choice 0 and its alternatives 1. Actions the mask
    /// forbids, and every action of a row not deciding, are infinite.
    pub fn teacher_labels(&mut self, teacher: Teacher) -> (Vec<usize>, Vec<[f32; N_ACTIONS]>) {
        let cz = self.config.world.cz_radius;
        let mut out = Vec::with_capacity(self.n_agents());
        let mut costs = Vec::with_capacity(self.n_agents());
        for slot in &self.slots {
            for a in &slot.agents {
                let mut cost = [f32::INFINITY; N_ACTIONS];
                if a.reason.is_none() {
                    out.push(0);
                    costs.push(cost);
                    continue;
                }
                // The world's controllers before this tick's decisions: `plan` rolls out
                // from the full state (the herders before this one in the tick decide
                // again there, as the world will).
                let controllers: Vec<_> = (0..slot.world.herders().len()).map(|h| slot.world.controller(h).cloned()).collect();
                let scene = Scene {
                    herders: slot.world.herders(),
                    targets: slot.world.targets(),
                    me: a.herder,
                    tick: slot.world.tick(),
                    cz_radius: cz,
                    chasing: &a.chasing,
                    controllers: &controllers,
                };
                let (choice, rolled) = match teacher {
                    Teacher::Sca => (self.sca.choose(&scene, a.current), Vec::new()),
                    Teacher::Plan => {
                        // The learner keeps its target between its decisions.
                        self.planner.set_follows_sca(false);
                        self.planner.plan_with_costs(&scene, a.current)
                    }
                };
                let action = v2::target_action(choice, &a.slots);
                let action = if a.mask[action] { action } else { observation::masked_argmax(&[0.0; N_ACTIONS], &a.mask) };
                let dearest = rolled.iter().map(|&(_, c)| c).fold(0.0, f64::max);
                for (k, c) in cost.iter_mut().enumerate() {
                    if !a.mask[k] {
                        continue;
                    }
                    let target = v2::action_target(k, &a.slots);
                    *c = match teacher {
                        Teacher::Sca => f32::from(u8::from(k != action)),
                        Teacher::Plan => {
                            rolled.iter().find(|&&(t, _)| Some(t) == target).map_or(dearest + 10.0, |&(_, c)| c) as f32
                        }
                    };
                }
                out.push(action);
                costs.push(cost);
            }
        }
        (out, costs)
    }

    /// Applies the deciding rows' actions (others are ignored) and runs every world to
    /// its next decision. An action outside the mask means "no target".
    pub fn step(&mut self, actions: &[usize]) -> Result<EventStepOut, EnvError> {
        if actions.len() != self.n_agents() {
            return Err(EnvError::BadActions(format!("{} actions for {} agents", actions.len(), self.n_agents())));
        }
        if let Some(a) = actions.iter().find(|&&a| a >= N_ACTIONS) {
            return Err(EnvError::BadActions(format!("action {a} out of range 0..{N_ACTIONS}")));
        }
        let mut out = EventStepOut::default();
        for w in 0..self.slots.len() {
            let slot = &mut self.slots[w];
            for (i, a) in slot.agents.iter_mut().enumerate() {
                if a.reason.take().is_none() {
                    continue;
                }
                let action = actions[w * self.per_world + i];
                let target = if a.mask[action] { v2::action_target(action, &a.slots) } else { None };
                let target = target.filter(|&t| !slot.world.targets()[t].contained);
                a.answer.store(target.unwrap_or(NOTHING), Ordering::Relaxed);
                a.decisions += 1;
                let st = slot.tick.as_mut().expect("a decision belongs to a tick being played");
                st.targets[a.herder] = target;
                st.cursor = a.herder + 1;
            }
            let start = self.slots[w].world.time();
            let (outcome, reward) = self.advance(w);
            let slot = &mut self.slots[w];
            let dt = slot.world.time() - start;
            slot.ret += reward;
            let (term, trunc) = match outcome {
                Some(Outcome::Contained) => (true, false),
                Some(Outcome::Timeout) => (false, true),
                None => (false, false),
            };
            for _ in 0..self.per_world {
                out.rewards.push(reward as f32);
                out.dt_s.push(dt as f32);
                out.terminated.push(term);
                out.truncated.push(trunc);
            }
            if outcome.is_some() {
                let hw = self.config.world.half_width;
                let cz = self.config.world.cz_radius;
                for a in &slot.agents {
                    let h = a.herder;
                    let chasing: Vec<Option<usize>> =
                        (0..slot.world.herders().len()).map(|o| slot.world.current_target(o)).collect();
                    let scene = Scene {
                        herders: slot.world.herders(),
                        targets: slot.world.targets(),
                        me: h,
                        tick: slot.world.tick(),
                        cz_radius: cz,
                        chasing: &chasing,
                        controllers: &[],
                    };
                    let (o, _) = v2::encode(&scene, slot.world.current_target(h), v2::Reason::Periodic, hw);
                    out.final_obs.push(Some(o));
                }
                out.episodes.push(Episode {
                    world: w,
                    contained: term,
                    duration_s: slot.world.time(),
                    steps: slot.agents[0].decisions,
                    ret: slot.ret,
                });
                let rng = slot.rng.clone();
                self.slots[w] = self.new_episode(rng);
                self.advance(w);
            } else {
                out.final_obs.extend((0..self.per_world).map(|_| None));
            }
            self.rows(w, &mut out);
        }
        Ok(out)
    }
}

impl TickState {
    fn new(world: &World) -> Self {
        Self { cursor: 0, targets: (0..world.herders().len()).map(|h| world.current_target(h)).collect() }
    }
}

/// Plays the tick on from the cursor as the world's `decide` will: each due herder in
/// slot order, the shared-target rule against the targets chosen so far, a heuristic
/// partner's choice computed, a learned herder's clock checked. Stops (true) at a
/// learned herder that decides, its observation ready; false once every herder is done.
fn process(
    world: &mut World,
    agents: &mut [Agent],
    partner: &mut Option<(usize, Partner)>,
    st: &mut TickState,
    yield_shared: bool,
    half_width: f64,
) -> bool {
    let n = world.herders().len();
    let cz = world.params().cz_radius;
    while st.cursor < n {
        let h = st.cursor;
        if !world.decision_due(h) {
            st.cursor += 1;
            continue;
        }
        let herders = world.herders();
        let targets = world.targets();
        // `World::decide`'s shared-target rule, against the targets held at h's turn.
        let shared = yield_shared
            && st.targets[h].is_some_and(|t| {
                let mine = (herders[h].pos - targets[t].pos).length();
                (0..n).any(|o| o != h && st.targets[o] == Some(t) && (herders[o].pos - targets[t].pos).length() < mine)
            });
        if shared {
            st.targets[h] = None;
        }
        let current = st.targets[h];
        let scene = Scene { herders, targets, me: h, tick: world.tick(), cz_radius: cz, chasing: &st.targets, controllers: &[] };
        if let Some(a) = agents.iter_mut().find(|a| a.herder == h) {
            if let Some(reason) = a.clock.check(&scene, current) {
                let (obs, slots) = v2::encode(&scene, current, reason, half_width);
                a.mask = v2::mask(&scene, &slots);
                a.obs = obs;
                a.slots = slots;
                a.reason = Some(reason);
                a.chasing = st.targets.clone();
                a.current = current;
                return true;
            }
        } else if let Some((_, mirror)) = partner.as_mut().filter(|(p, _)| *p == h) {
            let choice = mirror.choose(&scene, current).filter(|&t| t < targets.len() && !targets[t].contained);
            st.targets[h] = choice;
        }
        st.cursor += 1;
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conditions::parse_conditions;
    use crate::params::{Profile, RewardParams};

    pub(crate) fn config(mode: Mode) -> EnvConfig {
        let model = Profile::Improved.params();
        let text = crate::shipped::condition_text("iniExperimentC").unwrap().1;
        let set = parse_conditions("iniExperimentC.csv", text, &model.world).unwrap();
        EnvConfig {
            mode,
            conditions: set.trials,
            time_limit_s: 300.0,
            seed: 7,
            world: model.world,
            dpmp: model.dpmp,
            selection: model.selection,
            reward: RewardParams::default(),
        }
    }

    fn play(env: &mut EventEnv, teacher: Teacher, episodes: usize) -> (Vec<Episode>, f64, u64) {
        let (mut done, mut ret, mut steps) = (Vec::new(), 0.0, 0);
        while done.len() < episodes {
            let a = env.teacher_actions(teacher);
            let out = env.step(&a).unwrap();
            ret += out.rewards[0] as f64;
            steps += 1;
            done.extend(out.episodes);
        }
        (done, ret, steps)
    }

    /// `plan`'s labels come with a cost per action: finite exactly where the mask allows,
    /// the teacher's pick a cheapest one, and the ones it did not pick dearer by what
    /// their rollouts said (not all equal).
    #[test]
    fn plan_labels_come_with_costs_and_the_pick_is_a_cheapest() {
        let mut env = EventEnv::new(config(Mode::HumanSensitive { partner: PolicyKind::Sca }), TimeReward::default(), 2).unwrap();
        let (mut checked, mut spread) = (0, 0.0f32);
        for _ in 0..40 {
            let (_, masks, deciding) = env.observe_all();
            let (actions, costs) = env.teacher_labels(Teacher::Plan);
            assert_eq!(actions, env.teacher_actions(Teacher::Plan), "the same rollouts, the same picks");
            for r in 0..actions.len() {
                if !deciding[r] {
                    assert!(costs[r].iter().all(|c| c.is_infinite()));
                    continue;
                }
                for k in 0..N_ACTIONS {
                    assert_eq!(costs[r][k].is_finite(), masks[r][k], "row {r} action {k}: {:?}", costs[r]);
                }
                let min = costs[r].iter().copied().fold(f32::INFINITY, f32::min);
                assert!(costs[r][actions[r]] <= min + 1e-3, "row {r}: picked {} of {:?}", actions[r], costs[r]);
                let max = costs[r].iter().copied().filter(|c| c.is_finite()).fold(0.0, f32::max);
                spread = spread.max(max - min);
                checked += 1;
            }
            env.step(&actions).unwrap();
        }
        assert!(checked >= 20, "{checked} decisions checked");
        assert!(spread > 1.0, "every candidate cost the same: {spread}");
    }

    /// Beside the human-like herder: one learned row per world, the partner in either
    /// slot with a rule of table 5.1, SCA's labels contain like SCA, the same seed the
    /// same episodes.
    #[test]
    fn beside_the_human_like_herder_the_episodes_play_and_repeat() {
        let run = || {
            let mut env = EventEnv::new(config(Mode::HumanLike), TimeReward::default(), 4).unwrap();
            assert_eq!(env.n_agents(), 4);
            let mut partners = Vec::new();
            for w in 0..4 {
                let (_, _, learned) = env.episode_setup(w);
                let p = 1 - learned[0];
                partners.push((p, env.world(w).selector_name(p).unwrap()));
            }
            let (eps, ret, steps) = play(&mut env, Teacher::Sca, 12);
            (partners, eps.iter().map(|e| (e.contained, e.duration_s.to_bits())).collect::<Vec<_>>(), ret.to_bits(), steps)
        };
        let (partners, eps, _, _) = run();
        assert!(partners.iter().all(|(_, n)| n.starts_with("humanlike:")), "{partners:?}");
        assert!(eps.iter().filter(|e| e.0).count() >= 10, "{eps:?}");
        assert_eq!(run().1, eps, "same seed, same episodes");
    }

    #[test]
    fn decisions_are_events_and_time_is_reported() {
        let mut env = EventEnv::new(config(Mode::HumanSensitive { partner: PolicyKind::Sca }), TimeReward::default(), 2).unwrap();
        let (_, _, deciding) = env.observe_all();
        assert!(deciding.iter().all(|&d| d), "everyone decides at the start (no target)");
        let a = env.teacher_actions(Teacher::Sca);
        let out = env.step(&a).unwrap();
        // The next event is at most the 2 s check away, and far more than one 0.25 s tick
        // unless something happened.
        assert!(out.dt_s.iter().all(|&d| d > 0.0 && d <= 2.0 + 1e-3), "{:?}", out.dt_s);
        assert!(out.rewards.iter().zip(&out.dt_s).all(|(&r, &d)| (r - (-d / 60.0)).abs() < 1e-4 || r > -d / 60.0));
        let (eps, _, steps) = play(&mut env, Teacher::Sca, 6);
        let e = &eps[0];
        assert!(e.steps < 200, "{e:?}: events, not every 0.25 s");
        assert!(steps > 0);
        // The return is minus the length in minutes plus the shaping (at most +0.1).
        if e.contained {
            assert!((e.ret + e.duration_s / 60.0 - 0.1).abs() < 0.3 + 1e-6, "{e:?}");
        }
    }

    #[test]
    fn sca_labels_through_the_events_contain_like_sca() {
        let mut env = EventEnv::new(config(Mode::HumanSensitive { partner: PolicyKind::Sca }), TimeReward::default(), 4).unwrap();
        let (eps, _, _) = play(&mut env, Teacher::Sca, 8);
        assert!(eps.iter().filter(|e| e.contained).count() >= 7, "{eps:?}");
    }

    #[test]
    fn self_play_asks_herders_of_one_tick_in_slot_order() {
        let mut env = EventEnv::new(config(Mode::SelfPlay), TimeReward::default(), 1).unwrap();
        let (_, _, deciding) = env.observe_all();
        assert_eq!(deciding, vec![true, false], "slot 0 first");
        let a = env.teacher_actions(Teacher::Sca);
        let out = env.step(&a).unwrap();
        assert_eq!(out.deciding, vec![false, true], "then slot 1, in the same tick");
        assert_eq!(out.dt_s, vec![0.0, 0.0]);
        assert_eq!(env.world(0).tick(), 0);
        // Slot 1 sees slot 0's fresh choice as the partner's target.
        let l = v2::layout(60.0);
        let idle = l.features.iter().position(|f| f == "other.idle").unwrap();
        assert_eq!(out.obs[1][idle], 0.0);
    }

    #[test]
    fn same_seed_same_episodes() {
        let run = || {
            let mut env = EventEnv::new(config(Mode::SelfPlay), TimeReward::default(), 2).unwrap();
            play(&mut env, Teacher::Sca, 3).0
        };
        assert_eq!(run(), run());
    }
}
