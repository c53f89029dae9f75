//! A vectorised training environment over [`World`] (SPEC §6): many worlds stepped in
//! one call, one environment step = one decision of the learned herders (0.25 s of
//! simulated time, the server's own decision clock). Pure like the rest of `sim`; the
//! Python bindings wrap it with numpy arrays, Gymnasium and PettingZoo.
//!
//! Agents are the learned herder slots: two per world in self-play (one shared policy
//! drives both), one per world in human-sensitive training (beside an SCA AA). Agent `i`
//! of world `w` is row `w * agents_per_world + i` of every array. A finished world is
//! reset at once (the SB3 `VecEnv` convention): its row then holds the next episode's
//! first observation, and [`StepOut::final_obs`] the last one of the ended episode.

use crate::conditions::TrialCondition;
use crate::headless::{Slot as HeadlessSlot, humanlike_slot, world_of_slots};
use crate::humanlike::HumanLikeParams;
use crate::observation::{self, ActionMask, N_ACTIONS, Observation, action_target};
use crate::params::{DpmpParams, ModelParams, Profile, RewardParams, SelectionParams, WorldParams};
use crate::selection::{Heuristic, PolicyKind, Scene, TargetSelector};
use crate::world::{Event, Outcome, World};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Who the learned herders train with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// SP-DRL: both herders are the learned policy.
    SelfPlay,
    /// HS-DRL: one learned herder beside a heuristic AA (SCA in the thesis).
    HumanSensitive {
        /// The partner's policy.
        partner: PolicyKind,
    },
    /// One learned herder beside the human-like herder (`humanlike`: table 5.1's rules
    /// drawn per episode, a reaction delay, heading noise), a stand-in for a participant.
    HumanLike,
}

impl Mode {
    /// Learned herders per world: 2 in self-play, 1 beside a partner.
    pub fn learned_per_world(self) -> usize {
        match self {
            Mode::SelfPlay => 2,
            Mode::HumanSensitive { .. } | Mode::HumanLike => 1,
        }
    }
}

/// How to build the environment.
#[derive(Clone, Debug)]
pub struct EnvConfig {
    /// Who trains with whom.
    pub mode: Mode,
    /// Episodes start from these rows (drawn uniformly); each needs two herder slots and
    /// at most five TAs.
    pub conditions: Vec<TrialCondition>,
    /// Episode length, s (truncation).
    pub time_limit_s: f64,
    /// Seed of the episode draws and of every world.
    pub seed: u64,
    /// Field and TA dynamics.
    pub world: WorldParams,
    /// Navigation of every herder.
    pub dpmp: DpmpParams,
    /// Decision timing.
    pub selection: SelectionParams,
    /// Reward per step.
    pub reward: RewardParams,
}

impl EnvConfig {
    /// The parameters every world runs with (named by the profile they match, if any).
    pub fn model(&self) -> ModelParams {
        let profile = Profile::ALL.into_iter().find(|p| {
            let m = p.params();
            m.world == self.world && m.dpmp == self.dpmp && m.selection == self.selection
        });
        ModelParams {
            profile: profile.unwrap_or_default(),
            world: self.world.clone(),
            dpmp: self.dpmp.clone(),
            selection: self.selection.clone(),
            overrides: Vec::new(),
        }
    }
}

/// A configuration the environment cannot run.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// No condition row has two herders and at most five TAs.
    #[error("no usable condition row: training needs rows with 2 herder slots and 1..=5 TAs (got {0} rows)")]
    NoConditions(usize),
    /// `n_worlds` was zero.
    #[error("an environment needs at least one world")]
    NoWorlds,
    /// The action array had the wrong length or an action out of range.
    #[error("{0}")]
    BadActions(String),
    /// The v2 "keep or switch" period is out of bounds ([`crate::observation::v2::check_period`]).
    #[error("{0}")]
    BadPeriod(String),
}

/// The action a learned herder's selector returns when asked, set from outside.
struct External(Arc<AtomicUsize>);

impl TargetSelector for External {
    fn name(&self) -> String {
        "learned".into()
    }
    fn choose(&mut self, _scene: &Scene, _current: Option<usize>) -> Option<usize> {
        action_target(self.0.load(Ordering::Relaxed))
    }
}

/// One world and its episode bookkeeping.
struct Slot {
    world: World,
    /// Herder indices of the learned agents, in agent order.
    learned: Vec<usize>,
    /// The action each learned agent's selector returns.
    actions: Vec<Arc<AtomicUsize>>,
    /// Steps and return of the running episode.
    steps: u64,
    ret: f64,
    rng: Pcg64Mcg,
}

/// An ended episode (reported in the step that ended it).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The world it ran in.
    pub world: usize,
    /// Every TA contained (else the time limit).
    pub contained: bool,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Decision steps.
    pub steps: u64,
    /// Undiscounted return of one agent (the reward is shared by the team).
    pub ret: f64,
}

/// What one [`VecEnv::step`] returns, one row per agent.
#[derive(Clone, Debug, Default)]
pub struct StepOut {
    /// Observations at the next decision (of the next episode where one ended).
    pub obs: Vec<Observation>,
    /// Allowed actions for `obs`.
    pub masks: Vec<ActionMask>,
    /// Reward since the last step.
    pub rewards: Vec<f32>,
    /// The episode ended with every TA contained.
    pub terminated: Vec<bool>,
    /// The episode hit the time limit.
    pub truncated: Vec<bool>,
    /// For ended episodes: the observation the episode ended on.
    pub final_obs: Vec<Option<Observation>>,
    /// Episodes that ended in this step.
    pub episodes: Vec<Episode>,
}

/// Many worlds, stepped together.
pub struct VecEnv {
    config: EnvConfig,
    slots: Vec<Slot>,
    per_world: usize,
    /// The heuristic used for [`VecEnv::reference_actions`].
    reference: Heuristic,
}

impl VecEnv {
    /// `n_worlds` worlds, each at the first decision of its first episode.
    pub fn new(mut config: EnvConfig, n_worlds: usize) -> Result<Self, EnvError> {
        if n_worlds == 0 {
            return Err(EnvError::NoWorlds);
        }
        let total = config.conditions.len();
        config.conditions.retain(|c| c.herders.len() == 2 && (1..=observation::MAX_TARGETS).contains(&c.targets.len()));
        if config.conditions.is_empty() {
            return Err(EnvError::NoConditions(total));
        }
        let per_world = config.mode.learned_per_world();
        let reference = Heuristic::new(PolicyKind::Sca, &config.selection);
        let mut env = Self { slots: Vec::with_capacity(n_worlds), config, per_world, reference };
        for w in 0..n_worlds {
            let rng = Pcg64Mcg::seed_from_u64(env.config.seed ^ (w as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let slot = env.new_episode(rng);
            env.slots.push(slot);
        }
        Ok(env)
    }

    /// Learned agents per world (2 in self-play, 1 in human-sensitive mode).
    pub fn agents_per_world(&self) -> usize {
        self.per_world
    }

    /// Rows of every array: worlds x agents per world.
    pub fn n_agents(&self) -> usize {
        self.slots.len() * self.per_world
    }

    /// Worlds.
    pub fn n_worlds(&self) -> usize {
        self.slots.len()
    }

    /// The world behind world index `w` (for tools: plots, checks).
    pub fn world(&self, w: usize) -> &World {
        &self.slots[w].world
    }

    fn new_episode(&self, mut rng: Pcg64Mcg) -> Slot {
        let c = &self.config;
        let cond = &c.conditions[(rng.next_u64() % c.conditions.len() as u64) as usize];
        let world_seed = rng.next_u64();
        let mut actions = Vec::new();
        let mut learned = Vec::new();
        let mut external = |h: usize| -> Box<dyn TargetSelector> {
            let a = Arc::new(AtomicUsize::new(0));
            actions.push(a.clone());
            learned.push(h);
            Box::new(External(a))
        };
        let model = c.model();
        let slots: Vec<HeadlessSlot> = match c.mode {
            Mode::SelfPlay => vec![external(0).into(), external(1).into()],
            Mode::HumanSensitive { .. } | Mode::HumanLike => {
                // Either slot, so the policy learns both starts.
                let learned_first = rng.next_u64() & 1 == 0;
                let partner = match c.mode {
                    Mode::HumanSensitive { partner } => {
                        HeadlessSlot::from(Box::new(Heuristic::new(partner, &c.selection)) as Box<dyn TargetSelector>)
                    }
                    _ => humanlike_slot(&HumanLikeParams::default(), cond, usize::from(learned_first), &model, rng.next_u64())
                        .expect("the default human-like settings are valid"),
                };
                if learned_first { vec![external(0).into(), partner] } else { vec![partner, external(1).into()] }
            }
        };
        let mut world = world_of_slots(cond, slots, &model, c.time_limit_s, world_seed);
        world.release_targets();
        Slot { world, learned, actions, steps: 0, ret: 0.0, rng }
    }

    fn observe(&self, w: usize, obs: &mut Vec<Observation>, masks: &mut Vec<ActionMask>) {
        let slot = &self.slots[w];
        for &h in &slot.learned {
            let scene = scene(&slot.world, h);
            obs.push(observation::encode(&scene, slot.world.current_target(h), self.config.world.half_width));
            masks.push(observation::mask(&scene));
        }
    }

    /// The current observation and mask of every agent.
    pub fn observe_all(&self) -> (Vec<Observation>, Vec<ActionMask>) {
        let (mut obs, mut masks) = (Vec::with_capacity(self.n_agents()), Vec::with_capacity(self.n_agents()));
        for w in 0..self.slots.len() {
            self.observe(w, &mut obs, &mut masks);
        }
        (obs, masks)
    }

    /// What SCA would choose for every agent now, as actions (for measuring agreement).
    pub fn reference_actions(&mut self) -> Vec<usize> {
        let mut out = Vec::with_capacity(self.n_agents());
        for slot in &self.slots {
            for &h in &slot.learned {
                let scene = scene(&slot.world, h);
                let choice = self.reference.choose(&scene, slot.world.current_target(h));
                out.push(choice.map_or(0, |t| t + 1));
            }
        }
        out
    }

    /// Whether each agent's action will be used by the next step (false while its
    /// herder pauses after a containment: the action is ignored then).
    pub fn decision_due(&self) -> Vec<bool> {
        self.slots.iter().flat_map(|s| s.learned.iter().map(|&h| s.world.decision_due(h))).collect()
    }

    /// Applies one action per agent and runs every world to its learned herders' next
    /// decision. An action outside the mask means "no target".
    pub fn step(&mut self, actions: &[usize]) -> Result<StepOut, EnvError> {
        if actions.len() != self.n_agents() {
            return Err(EnvError::BadActions(format!("{} actions for {} agents", actions.len(), self.n_agents())));
        }
        if let Some(a) = actions.iter().find(|&&a| a >= N_ACTIONS) {
            return Err(EnvError::BadActions(format!("action {a} out of range 0..{N_ACTIONS}")));
        }
        let n = self.n_agents();
        let mut out = StepOut {
            obs: Vec::with_capacity(n),
            masks: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
            episodes: Vec::new(),
        };
        let r = self.config.reward.clone();
        for w in 0..self.slots.len() {
            let slot = &mut self.slots[w];
            for (i, a) in slot.actions.iter().enumerate() {
                a.store(actions[w * self.per_world + i], Ordering::Relaxed);
            }
            let n_ta = slot.world.targets().len() as f64;
            let mut reward = r.step;
            let outcome = loop {
                let outcome = slot.world.step();
                for e in slot.world.drain_events() {
                    match e.event {
                        Event::Contained { .. } => reward += r.contained / n_ta,
                        Event::Escaped { .. } => reward += r.escaped / n_ta,
                        _ => {}
                    }
                }
                if outcome.is_some() {
                    break outcome;
                }
                slot.world.release_targets();
                if slot.learned.iter().any(|&h| slot.world.decision_due(h)) {
                    break None;
                }
            };
            slot.steps += 1;
            slot.ret += reward;
            let (term, trunc) = match outcome {
                Some(Outcome::Contained) => (true, false),
                Some(Outcome::Timeout) => (false, true),
                None => (false, false),
            };
            for _ in 0..self.per_world {
                out.rewards.push(reward as f32);
                out.terminated.push(term);
                out.truncated.push(trunc);
            }
            if outcome.is_some() {
                let (mut last, mut last_masks) = (Vec::new(), Vec::new());
                self.observe(w, &mut last, &mut last_masks);
                out.final_obs.extend(last.into_iter().map(Some));
                let slot = &self.slots[w];
                out.episodes.push(Episode {
                    world: w,
                    contained: term,
                    duration_s: slot.world.time(),
                    steps: slot.steps,
                    ret: slot.ret,
                });
                let rng = slot.rng.clone();
                self.slots[w] = self.new_episode(rng);
            } else {
                out.final_obs.extend((0..self.per_world).map(|_| None));
            }
            self.observe(w, &mut out.obs, &mut out.masks);
        }
        Ok(out)
    }
}

fn scene(world: &World, h: usize) -> Scene<'_> {
    Scene {
        herders: world.herders(),
        targets: world.targets(),
        me: h,
        tick: world.tick(),
        cz_radius: world.params().cz_radius,
        chasing: &[],
        controllers: &[],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conditions::parse_conditions;

    fn config(mode: Mode) -> EnvConfig {
        let world = WorldParams::default();
        let text = crate::shipped::condition_text("iniExperimentC").unwrap().1;
        let set = parse_conditions("iniExperimentC.csv", text, &world).unwrap();
        EnvConfig {
            mode,
            conditions: set.trials,
            time_limit_s: 300.0,
            seed: 7,
            world,
            dpmp: DpmpParams::default(),
            selection: SelectionParams::default(),
            reward: RewardParams::default(),
        }
    }

    /// Plays SCA's choice for every agent until `episodes` episodes ended.
    fn play_sca(env: &mut VecEnv, episodes: usize) -> Vec<Episode> {
        let mut done = Vec::new();
        while done.len() < episodes {
            let a = env.reference_actions();
            done.extend(env.step(&a).unwrap().episodes);
        }
        done
    }

    #[test]
    fn one_step_is_one_decision_period() {
        let mut env = VecEnv::new(config(Mode::SelfPlay), 3).unwrap();
        assert_eq!(env.n_agents(), 6);
        let (obs, masks) = env.observe_all();
        assert_eq!(obs.len(), 6);
        assert!(masks.iter().all(|m| m[0]));
        for _ in 0..8 {
            env.step(&[0; 6]).unwrap();
        }
        // 8 decisions at 12.5 ticks each: tick 100 (decisions at 0, 13, 25, ...).
        assert_eq!(env.world(0).tick(), 100);
    }

    #[test]
    fn sca_actions_through_the_env_contain_every_target() {
        let mut env = VecEnv::new(config(Mode::HumanSensitive { partner: PolicyKind::Sca }), 4).unwrap();
        let eps = play_sca(&mut env, 8);
        let contained = eps.iter().filter(|e| e.contained).count();
        assert!(contained >= 7, "{eps:?}");
        // A full containment earns 0.6 minus the step costs.
        let e = eps.iter().find(|e| e.contained).unwrap();
        // Escapes cost twice what their re-containment earns back, so 0.6 is the ceiling.
        assert!(e.ret > 0.0 && e.ret <= 0.6 - 0.0001 * e.steps as f64 + 1e-9, "{e:?}");
    }

    #[test]
    fn same_seed_same_episodes() {
        let run = || {
            let mut env = VecEnv::new(config(Mode::SelfPlay), 2).unwrap();
            play_sca(&mut env, 3)
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn bad_actions_are_refused() {
        let mut env = VecEnv::new(config(Mode::SelfPlay), 1).unwrap();
        assert!(env.step(&[0]).is_err());
        assert!(env.step(&[0, 6]).is_err());
        assert!(matches!(VecEnv::new(config(Mode::SelfPlay), 0), Err(EnvError::NoWorlds)));
        let mut c = config(Mode::SelfPlay);
        c.conditions.clear();
        assert!(matches!(VecEnv::new(c, 1), Err(EnvError::NoConditions(0))));
    }
}
