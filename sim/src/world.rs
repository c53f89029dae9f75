//! The herding world: field, TAs, herders, trial rules and events. One `step` = one tick.

use crate::controller::AaController;
use crate::dpmp::{predicted_rest_point, repulsion};
use crate::geom::wrap;
use crate::params::{DpmpParams, SelectionParams, WorldParams};
use crate::selection::{Scene, TargetSelector};
use glam::DVec2;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// A target agent ("cow").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetAgent {
    /// Position on the plane, m.
    pub pos: DVec2,
    /// Velocity, m/s.
    pub vel: DVec2,
    /// Inside the CZ and slower than `contained_speed`: judged every tick (the thesis), or,
    /// with `WorldParams::containment_latches`, kept from then until it leaves the CZ.
    pub contained: bool,
    /// Inside the CZ, not contained, and predicted to come to rest inside it with
    /// every herder where it is (`WorldParams::settle_margin`).
    pub settling: bool,
}

/// Whether a herder is driven by a person or by the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HerderKind {
    /// A participant's keys and yaw (SPEC §3).
    Human,
    /// The DPMP model with a target selector (SPEC §4–6).
    Artificial,
}

/// A herder's kinematic state, the same for humans and AAs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Herder {
    /// Human or artificial.
    pub kind: HerderKind,
    /// Position on the plane, m.
    pub pos: DVec2,
    /// Heading (yaw), radians from +y clockwise.
    pub heading: f64,
    /// Velocity of the last tick, m/s.
    pub vel: DVec2,
}

/// Held movement keys, bit flags (SPEC §3).
pub mod keys {
    /// Forward.
    pub const W: u8 = 1;
    /// Strafe left.
    pub const A: u8 = 2;
    /// Back.
    pub const S: u8 = 4;
    /// Strafe right.
    pub const D: u8 = 8;
}

/// One tick's input of a human herder.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HumanInput {
    /// Held keys, [`keys`] bit flags.
    pub keys: u8,
    /// Body yaw, radians from +y clockwise.
    pub yaw: f64,
}

impl HumanInput {
    /// The velocity these keys give at `speed`: 5 m/s in any direction, diagonal included.
    pub fn velocity(&self, speed: f64) -> DVec2 {
        let fwd = f64::from(self.keys & keys::W != 0) - f64::from(self.keys & keys::S != 0);
        let right = f64::from(self.keys & keys::D != 0) - f64::from(self.keys & keys::A != 0);
        let (s, c) = self.yaw.sin_cos();
        let d = DVec2::new(s, c) * fwd + DVec2::new(c, -s) * right;
        if d.length_squared() > 0.0 { d.normalize() * speed } else { DVec2::ZERO }
    }
}

/// How a herder slot is driven, as given to [`World::new`].
// Built once per herder and trial, and moved into the world: the size of its parameters
// does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Controller {
    /// Driven by [`World::set_input`].
    Human,
    /// The DPMP model with this target selector.
    Artificial {
        /// Navigation parameters.
        dpmp: DpmpParams,
        /// Decision timing.
        selection: SelectionParams,
        /// The policy.
        selector: Box<dyn TargetSelector>,
    },
}

/// A herder slot's start: pose and controller.
pub struct HerderSetup {
    /// Start position, m.
    pub pos: DVec2,
    /// Start heading, radians.
    pub heading: f64,
    /// Who drives it.
    pub controller: Controller,
}

/// Everything a trial starts from.
pub struct TrialSetup {
    /// Herder slots, in the condition file's order (players, then AAs).
    pub herders: Vec<HerderSetup>,
    /// TA start positions (at rest).
    pub targets: Vec<DVec2>,
    /// Time limit, s: reaching it ends the trial with [`Outcome::Timeout`].
    pub time_limit_s: f64,
    /// Seed of every random draw (only the optional TA noise today).
    pub seed: u64,
}

/// How a trial ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Every TA contained at the same tick.
    Contained,
    /// The time limit was reached first.
    Timeout,
}

/// Something that happened during a tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// A herder came within `engagement_radius` of a TA.
    EngagementStarted { herder: usize, target: usize },
    /// A herder left `engagement_radius` of a TA.
    EngagementEnded { herder: usize, target: usize },
    /// A TA became contained.
    Contained { target: usize },
    /// A contained TA left the CZ.
    Escaped { target: usize },
    /// An AA's target selection changed.
    TargetChanged { herder: usize, from: Option<usize>, to: Option<usize> },
    /// An AA's selector failed at a decision and kept its last target (the message is in
    /// [`World::drain_selector_errors`]).
    SelectorFailed { herder: usize },
    /// The progress watchdog (`SelectionParams::watchdog_s`): no uncontained TA came
    /// closer to the CZ, nor this AA closer to the TA it chases, for that long, and its
    /// guarded selector gives way to SCA.
    FallbackStarted { herder: usize },
    /// Progress again: the AA's own selector decides from here.
    FallbackEnded { herder: usize },
    /// The trial ended.
    TrialEnded { outcome: Outcome },
}

/// An event and the tick it happened in (the tick count after the step).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimedEvent {
    /// `World::tick()` right after the step that produced it.
    pub tick: u64,
    /// What happened.
    pub event: Event,
}

/// The model's private state of an AA: its controller (decision clock, heading rate,
/// target), its selector and the selection rules `World` applies around them.
struct Artificial {
    ctl: AaController,
    selector: Box<dyn TargetSelector>,
    /// `SelectionParams::release_settling`.
    release_settling: bool,
    /// `SelectionParams::yield_shared_target`.
    yield_shared: bool,
    /// The target dropped this tick by [`World::release_targets`], for the
    /// `TargetChanged` event `decide` emits.
    dropped: Option<usize>,
    /// The progress watchdog (guarded selectors only).
    fallback: Option<Watchdog>,
    /// Whether the fallback decides now.
    in_fallback: bool,
}

/// The progress watchdog of one guarded AA (`SelectionParams::watchdog_s`).
struct Watchdog {
    /// Who decides while the field is stalled.
    sca: Box<dyn TargetSelector>,
    /// Ticks without progress before it does.
    limit: u64,
    /// The tick this AA last came [`WATCHDOG_APPROACH_M`] closer to the TA it chases than
    /// it had been since the field's last progress: a walk to a far TA is not a stall.
    /// Counted only while its own selector decides.
    approach_at: u64,
    /// Per TA: this AA's distance to it at the field's last progress, or at its last
    /// approach to it since then.
    best: Vec<f64>,
    /// Its SCA's decisions that changed the target in force: a hand-over that only keeps
    /// the AA's own choice changes nothing.
    changes: u32,
}

/// The herding field and everyone in it. Pure: stepping it does no I/O and reads no clock.
pub struct World {
    params: WorldParams,
    tick: u64,
    time_limit_ticks: u64,
    targets: Vec<TargetAgent>,
    herders: Vec<Herder>,
    /// Per herder slot: the human's latest input, or `None` for an AA.
    inputs: Vec<HumanInput>,
    /// Per herder slot: the AA's model state, or `None` for a human.
    artificial: Vec<Option<Artificial>>,
    /// `engaged[h * n_targets + t]`: herder `h` within engagement radius of TA `t`.
    engaged: Vec<bool>,
    /// Per TA: contained at some tick since it last entered the CZ (leaving is an escape).
    been_contained: Vec<bool>,
    /// Travelled distance per herder, m.
    path_length: Vec<f64>,
    outcome: Option<Outcome>,
    events: Vec<TimedEvent>,
    /// Selector failures not yet drained: (tick, herder, message).
    selector_errors: Vec<(u64, usize, String)>,
    rng: Pcg64Mcg,
    /// Scratch: herder positions at the start of the tick.
    scratch_pos: Vec<DVec2>,
    /// Scratch: each herder's current target at a decision (`Scene::chasing`).
    scratch_chasing: Vec<Option<usize>>,
    /// Scratch: each AA's controller at a decision (`Scene::controllers`).
    scratch_ctl: Vec<Option<AaController>>,
    /// The watchdog's measure of progress: per TA, the least distance to the CZ's centre
    /// since the last progress, and the TAs contained then.
    progress_best: Vec<f64>,
    progress_contained: usize,
    /// The tick of the last progress.
    progress_at: u64,
    /// Stall relief (`DpmpParams::stall_relief_s`): after this many ticks without progress
    /// (the least of the AAs that have it; `None`: no AA has)...
    relief_after: Option<u64>,
    /// ... it is on, until more TAs are contained than this.
    relief: Option<usize>,
}

/// The seed of slot `slot`'s own random stream (an AA's heading noise) in a trial seeded
/// with `seed`: SplitMix64 of both, so slots and seeds never share a stream with each
/// other or with the world's TA noise.
pub fn slot_seed(seed: u64, slot: u64) -> u64 {
    let mut z = seed ^ slot.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What counts as progress for the watchdog: a TA this much closer to the CZ's centre
/// than it has been since the last progress, m.
pub const WATCHDOG_PROGRESS_M: f64 = 0.5;

/// What also keeps a guarded AA's own selector deciding: the AA this much closer to the TA
/// it chases than it has been since the field's last progress (or its own last approach
/// to that TA), m. Walking to a far TA while the others rest is not a stall; circling a
/// TA, or turning back and forth between two, soon stops coming closer.
pub const WATCHDOG_APPROACH_M: f64 = 1.0;

impl World {
    /// A world at tick 0 with everyone at their start and every TA at rest.
    pub fn new(setup: TrialSetup, params: WorldParams) -> Self {
        let n_h = setup.herders.len();
        let n_t = setup.targets.len();
        let mut herders = Vec::with_capacity(n_h);
        let mut artificial = Vec::with_capacity(n_h);
        let mut inputs = Vec::with_capacity(n_h);
        let mut relief_after: Option<u64> = None;
        for h in setup.herders {
            let kind = match h.controller {
                Controller::Human => {
                    artificial.push(None);
                    HerderKind::Human
                }
                Controller::Artificial { dpmp, selection, selector } => {
                    let watchdog_ticks = (selection.watchdog_s / params.dt).round();
                    let relief_ticks = (dpmp.stall_relief_s / params.dt).round();
                    if relief_ticks >= 1.0 && relief_ticks.is_finite() {
                        let t = relief_ticks as u64;
                        relief_after = Some(relief_after.map_or(t, |r| r.min(t)));
                    }
                    let fallback = (selector.guarded() && watchdog_ticks >= 1.0 && watchdog_ticks.is_finite()).then(|| {
                        let sca = crate::selection::Heuristic::new(crate::selection::PolicyKind::Sca, &selection);
                        Watchdog {
                            sca: Box::new(sca) as Box<dyn TargetSelector>,
                            limit: watchdog_ticks as u64,
                            approach_at: 0,
                            best: vec![f64::INFINITY; n_t],
                            changes: 0,
                        }
                    });
                    let mut ctl = AaController::new(dpmp, &selection, params.dt);
                    ctl.seed_noise(slot_seed(setup.seed, herders.len() as u64));
                    artificial.push(Some(Artificial {
                        ctl,
                        selector,
                        release_settling: selection.release_settling,
                        yield_shared: selection.yield_shared_target,
                        dropped: None,
                        fallback,
                        in_fallback: false,
                    }));
                    HerderKind::Artificial
                }
            };
            inputs.push(HumanInput { keys: 0, yaw: h.heading });
            herders.push(Herder { kind, pos: h.pos, heading: wrap(h.heading), vel: DVec2::ZERO });
        }
        let targets =
            setup.targets.iter().map(|&pos| TargetAgent { pos, vel: DVec2::ZERO, contained: false, settling: false }).collect();
        let mut w = Self {
            time_limit_ticks: (setup.time_limit_s / params.dt).round() as u64,
            params,
            tick: 0,
            targets,
            herders,
            inputs,
            artificial,
            engaged: vec![false; n_h * n_t],
            been_contained: vec![false; n_t],
            path_length: vec![0.0; n_h],
            outcome: None,
            events: Vec::new(),
            selector_errors: Vec::new(),
            rng: Pcg64Mcg::seed_from_u64(setup.seed),
            scratch_pos: Vec::with_capacity(n_h),
            scratch_chasing: Vec::with_capacity(n_h),
            scratch_ctl: Vec::with_capacity(n_h),
            progress_best: setup.targets.iter().map(|p| p.length()).collect(),
            progress_contained: 0,
            progress_at: 0,
            relief_after,
            relief: None,
        };
        // Engagements that hold at the start count from tick 0.
        w.update_engagement();
        w
    }

    /// Puts TA `i` at `pos` with velocity `vel` (building scenes in tests and tools).
    pub fn place_target(&mut self, i: usize, pos: DVec2, vel: DVec2) {
        self.targets[i].pos = pos;
        self.targets[i].vel = vel;
    }

    /// Goes on from `scene`, the state of another world at one of its decisions (a
    /// planner's rollout): its tick, its TAs (velocities and flags included), its herders,
    /// and each AA's controller (decision clock, heading rate, target) where the scene
    /// carries one and this world's slot is an AA too. This world keeps its own
    /// selectors, and its time limit now counts from the scene's tick. Stepped from here
    /// with the same selectors it goes on as the other world would (the herder deciding
    /// in the scene is asked again at once; the herders before it in that tick are not).
    pub fn resume_from(&mut self, scene: &Scene) {
        self.time_limit_ticks += scene.tick;
        self.tick = scene.tick;
        for (i, t) in scene.targets.iter().enumerate().take(self.targets.len()) {
            self.targets[i] = *t;
            self.been_contained[i] = t.contained;
        }
        for (h, s) in scene.herders.iter().enumerate().take(self.herders.len()) {
            self.herders[h] = Herder { kind: self.herders[h].kind, ..*s };
        }
        for (h, ctl) in scene.controllers.iter().enumerate().take(self.herders.len()) {
            if let (Some(ctl), Some(aa)) = (ctl, self.artificial[h].as_mut()) {
                aa.ctl = ctl.clone();
            }
        }
        self.engaged.iter_mut().for_each(|e| *e = false);
        self.update_engagement();
        self.events.clear();
        self.note_progress(true);
    }

    /// The watchdog's bookkeeping after a step (`restart`: progress now, whatever the field).
    fn note_progress(&mut self, restart: bool) {
        let contained = self.targets.iter().filter(|t| t.contained).count();
        let mut progress = restart || contained > self.progress_contained;
        for (best, t) in self.progress_best.iter_mut().zip(&self.targets) {
            let d = t.pos.length();
            if restart || (!t.contained && d < *best - WATCHDOG_PROGRESS_M) {
                progress = true;
            }
        }
        if progress {
            self.progress_at = self.tick;
            self.progress_contained = contained;
            for (best, t) in self.progress_best.iter_mut().zip(&self.targets) {
                *best = t.pos.length();
            }
        }
        self.progress_contained = self.progress_contained.min(contained);
        // Each guarded AA's own approach to the TA it chases.
        for (h, aa) in self.artificial.iter_mut().enumerate() {
            let Some(aa) = aa.as_mut() else { continue };
            let Some(dog) = aa.fallback.as_mut() else { continue };
            let me = self.herders[h].pos;
            if progress {
                dog.approach_at = self.tick;
                for (best, t) in dog.best.iter_mut().zip(&self.targets) {
                    *best = (t.pos - me).length();
                }
            } else if let Some(t) = aa.ctl.target().filter(|_| !aa.in_fallback) {
                let d = (self.targets[t].pos - me).length();
                if d < dog.best[t] - WATCHDOG_APPROACH_M {
                    dog.best[t] = d;
                    dog.approach_at = self.tick;
                }
            }
        }
    }

    /// Stall relief (`DpmpParams::stall_relief_s`) for this tick's AA steps: on once the
    /// trial has gone `relief_after` ticks without progress, off once another TA is
    /// contained (not at the first progress: a TA pushed 0.5 m closer but still outside
    /// would bring the obstacles back and the stall with them).
    fn update_relief(&mut self) {
        let contained = self.targets.iter().filter(|t| t.contained).count();
        if self.relief.is_some_and(|c| contained > c) {
            self.relief = None;
        }
        if self.relief.is_none() && self.relief_after.is_some_and(|n| self.tick - self.progress_at >= n) {
            self.relief = Some(contained);
        }
    }

    /// Whether stall relief is on (`DpmpParams::stall_relief_s`): the AAs' contained-TA
    /// obstacles are left out while the trial is stalled.
    pub fn stall_relief(&self) -> bool {
        self.relief.is_some()
    }

    /// Ticks since the watchdog last saw progress.
    pub fn ticks_without_progress(&self) -> u64 {
        self.tick - self.progress_at
    }

    /// AA `h`'s controller (`None` for a human slot).
    pub fn controller(&self, h: usize) -> Option<&AaController> {
        self.artificial.get(h).and_then(|a| a.as_ref()).map(|a| &a.ctl)
    }

    /// Sets a human herder's input for the next ticks (until replaced). Ignored for AAs.
    pub fn set_input(&mut self, herder: usize, input: HumanInput) {
        if let Some(slot) = self.inputs.get_mut(herder) {
            *slot = input;
        }
    }

    /// A human herder's tick already stepped with `used` should have had `actual` (its
    /// input came late, and a server repeated the one before): the herder moves by the
    /// difference of the two steps, held inside the field, as if that tick had applied
    /// `actual` (exact away from the walls). Ignored for AAs.
    pub fn amend_human_step(&mut self, herder: usize, used: HumanInput, actual: HumanInput) {
        if self.artificial.get(herder).is_none_or(|a| a.is_some()) {
            return;
        }
        let speed = self.params.human_speed;
        let delta = (actual.velocity(speed) - used.velocity(speed)) * self.params.dt;
        let (pos, _) = self.clamp_to_field(self.herders[herder].pos + delta, DVec2::ZERO, self.params.herder_radius);
        self.herders[herder].pos = pos;
        // The path as that tick's step would have measured it (away from the walls).
        let longer = (actual.velocity(speed).length() - used.velocity(speed).length()) * self.params.dt;
        self.path_length[herder] = (self.path_length[herder] + longer).max(0.0);
    }

    /// Ticks stepped so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }
    /// Simulated time, s (`tick * dt`).
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.params.dt
    }
    /// The parameters the world runs with.
    pub fn params(&self) -> &WorldParams {
        &self.params
    }
    /// Every TA slot.
    pub fn targets(&self) -> &[TargetAgent] {
        &self.targets
    }
    /// Every herder slot.
    pub fn herders(&self) -> &[Herder] {
        &self.herders
    }
    /// The latest input of herder `h` (humans; an AA's slot holds its start heading).
    pub fn input(&self, h: usize) -> HumanInput {
        self.inputs[h]
    }
    /// The current target of AA `h` (`None` for humans and idle AAs).
    pub fn current_target(&self, h: usize) -> Option<usize> {
        self.artificial.get(h).and_then(|a| a.as_ref()).and_then(|a| a.ctl.target())
    }
    /// How often AA `h`'s watchdog fallback changed the target in force (0 for a human or
    /// an unguarded AA): whether a hand-over did anything.
    pub fn fallback_changes(&self, h: usize) -> u32 {
        self.artificial.get(h).and_then(|a| a.as_ref()).and_then(|a| a.fallback.as_ref()).map_or(0, |d| d.changes)
    }
    /// The selector name of AA `h` (provenance).
    pub fn selector_name(&self, h: usize) -> Option<String> {
        self.artificial.get(h).and_then(|a| a.as_ref()).map(|a| a.selector.name())
    }
    /// Distance travelled by each herder so far, m.
    pub fn path_lengths(&self) -> &[f64] {
        &self.path_length
    }
    /// `Some` once the trial has ended.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }
    /// Whether herder `h` is within engagement radius of TA `t`.
    pub fn engaged(&self, h: usize, t: usize) -> bool {
        self.engaged[h * self.targets.len() + t]
    }
    /// Takes the events of the ticks stepped since the last call.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, TimedEvent> {
        self.events.drain(..)
    }
    /// Selector failures since the last call: (tick, herder, message).
    pub fn drain_selector_errors(&mut self) -> std::vec::Drain<'_, (u64, usize, String)> {
        self.selector_errors.drain(..)
    }

    /// Events not yet drained.
    pub fn events(&self) -> &[TimedEvent] {
        &self.events
    }

    fn emit(&mut self, event: Event) {
        self.events.push(TimedEvent { tick: self.tick, event });
    }

    /// Advances one tick of `dt`. Does nothing once the trial has ended.
    pub fn step(&mut self) -> Option<Outcome> {
        if self.outcome.is_some() {
            return self.outcome;
        }
        let dt = self.params.dt;
        self.decide();

        // Forces from the state at the start of the tick; then semi-implicit Euler.
        self.scratch_pos.clear();
        self.scratch_pos.extend(self.herders.iter().map(|h| h.pos));
        for i in 0..self.targets.len() {
            let t = self.targets[i];
            let mut acc = repulsion(t.pos, self.scratch_pos.iter().copied(), &self.params) - self.params.ta_drag * t.vel;
            acc += self.wall_push(t.pos);
            let mut vel = t.vel + acc * dt;
            if self.params.ta_noise > 0.0 {
                let nx: f64 = StandardNormal.sample(&mut self.rng);
                let ny: f64 = StandardNormal.sample(&mut self.rng);
                vel += DVec2::new(nx, ny) * (self.params.ta_noise * dt.sqrt());
            }
            // The centre may reach the wall itself: the push acts over the last body radius.
            let (pos, vel) = self.clamp_to_field(t.pos + vel * dt, vel, 0.0);
            self.targets[i].pos = pos;
            self.targets[i].vel = vel;
        }
        self.update_relief();
        for h in 0..self.herders.len() {
            let vel = match self.artificial[h].is_some() {
                false => {
                    let input = self.inputs[h];
                    self.herders[h].heading = wrap(input.yaw);
                    input.velocity(self.params.human_speed)
                }
                true => {
                    let aa = self.artificial[h].as_mut().expect("artificial herder");
                    aa.ctl.set_relieved(self.relief.is_some());
                    let steer = aa.ctl.step(h, self.herders[h].heading, &self.scratch_pos, &self.targets, &self.params);
                    self.herders[h].heading = steer.heading;
                    steer.velocity
                }
            };
            let old = self.herders[h].pos;
            let (pos, vel) = self.clamp_to_field(old + vel * dt, vel, self.params.herder_radius);
            self.herders[h].pos = pos;
            self.herders[h].vel = vel;
            self.path_length[h] += (pos - old).length();
        }
        self.tick += 1;
        self.update_containment();
        self.update_engagement();
        self.note_progress(false);
        if self.targets.iter().all(|t| t.contained) {
            self.finish(Outcome::Contained);
        } else if self.tick >= self.time_limit_ticks {
            self.finish(Outcome::Timeout);
        }
        self.outcome
    }

    fn finish(&mut self, outcome: Outcome) {
        self.outcome = Some(outcome);
        self.emit(Event::TrialEnded { outcome });
    }

    /// Table 6.1 step 3 for every AA: a contained (or settling) target is dropped and the
    /// decision clock restarts after the pause. Idempotent within a tick; `step` calls it
    /// first, and a trainer calls it before [`World::decision_due`] to see the state the
    /// selector will see.
    pub fn release_targets(&mut self) {
        for aa in self.artificial.iter_mut().flatten() {
            if let Some(t) = aa.ctl.target()
                && (self.targets[t].contained || (aa.release_settling && self.targets[t].settling))
            {
                aa.dropped = aa.ctl.release(self.tick);
            }
        }
    }

    /// Whether the next `step` asks AA `h`'s selector (after [`World::release_targets`]);
    /// false for a human slot and once the trial has ended.
    pub fn decision_due(&self, h: usize) -> bool {
        self.outcome.is_none() && self.artificial[h].as_ref().is_some_and(|aa| aa.ctl.decision_due(self.tick))
    }

    /// Table 6.1 step 4 for every AA: ask the selector at each decision tick.
    fn decide(&mut self) {
        self.release_targets();
        for h in 0..self.herders.len() {
            // Another AA chasing the same TA from closer (`yield_shared_target`).
            let shared =
                self.artificial[h].as_ref().and_then(|aa| aa.ctl.target().filter(|_| aa.yield_shared)).is_some_and(|t| {
                    let mine = (self.herders[h].pos - self.targets[t].pos).length();
                    self.artificial.iter().enumerate().any(|(o, other)| {
                        o != h
                            && other.as_ref().is_some_and(|x| x.ctl.target() == Some(t))
                            && (self.herders[o].pos - self.targets[t].pos).length() < mine
                    })
                });
            // What everyone chases (`Scene::chasing`), on decision ticks only.
            if self.decision_due(h) {
                self.scratch_chasing.clear();
                self.scratch_chasing.extend(self.artificial.iter().map(|a| a.as_ref().and_then(|a| a.ctl.target())));
                self.scratch_ctl.clear();
                self.scratch_ctl.extend(self.artificial.iter().map(|a| a.as_ref().map(|a| a.ctl.clone())));
            }
            let Some(aa) = self.artificial[h].as_mut() else {
                continue;
            };
            let mut change = aa.dropped.take().map(|t| (Some(t), None));
            // The watchdog: a guarded selector gives way to SCA while nothing progresses.
            if let Some(dog) = &aa.fallback {
                // In the fallback, only the field's progress hands the choice back.
                let since = if aa.in_fallback { self.progress_at } else { self.progress_at.max(dog.approach_at) };
                let stalled = self.tick - since >= dog.limit;
                if stalled != aa.in_fallback {
                    aa.in_fallback = stalled;
                    let event = if stalled { Event::FallbackStarted { herder: h } } else { Event::FallbackEnded { herder: h } };
                    self.events.push(TimedEvent { tick: self.tick + 1, event });
                }
            }
            if aa.ctl.decision_due(self.tick) {
                let held = aa.ctl.target();
                let mut current = held;
                if shared {
                    // Choose afresh: the selector's "closer to another herder" rule now
                    // steers this herder to a TA of its own, if there is one.
                    change = Some((current.take(), None));
                }
                self.scratch_chasing[h] = current;
                let scene = Scene {
                    herders: &self.herders,
                    targets: &self.targets,
                    me: h,
                    tick: self.tick,
                    cz_radius: self.params.cz_radius,
                    chasing: &self.scratch_chasing,
                    controllers: &self.scratch_ctl,
                };
                let choice = match aa.fallback.as_mut().filter(|_| aa.in_fallback) {
                    Some(dog) => dog.sca.choose(&scene, current),
                    None => aa.selector.choose(&scene, current),
                };
                if let Some(message) = aa.selector.take_error() {
                    self.selector_errors.push((self.tick + 1, h, message));
                    self.events.push(TimedEvent { tick: self.tick + 1, event: Event::SelectorFailed { herder: h } });
                }
                // A selector may only pick an existing, uncontained TA.
                let choice = choice.filter(|&t| t < self.targets.len() && !self.targets[t].contained);
                if let Some(dog) = aa.fallback.as_mut().filter(|_| aa.in_fallback && choice != held) {
                    dog.changes += 1;
                }
                if choice != current {
                    let from = change.map_or(current, |(f, _)| f);
                    change = Some((from, choice));
                }
                aa.ctl.decided(self.tick, choice);
            }
            if let Some((from, to)) = change.filter(|(f, t)| f != t) {
                // Stamped like every event: the tick count after this step.
                self.events.push(TimedEvent { tick: self.tick + 1, event: Event::TargetChanged { herder: h, from, to } });
            }
        }
    }

    fn wall_push(&self, p: DVec2) -> DVec2 {
        let (hx, hy, r, f) = (self.params.half_width, self.params.half_depth, self.params.ta_radius, self.params.wall_push);
        let mut a = DVec2::ZERO;
        if p.x >= hx - r {
            a.x -= f;
        }
        if p.x <= -hx + r {
            a.x += f;
        }
        if p.y >= hy - r {
            a.y -= f;
        }
        if p.y <= -hy + r {
            a.y += f;
        }
        a
    }

    /// Keeps a body of radius `r` inside the walls, cancelling outward velocity.
    fn clamp_to_field(&self, mut pos: DVec2, mut vel: DVec2, r: f64) -> (DVec2, DVec2) {
        let hx = self.params.half_width - r;
        let hy = self.params.half_depth - r;
        if pos.x > hx {
            pos.x = hx;
            vel.x = vel.x.min(0.0);
        } else if pos.x < -hx {
            pos.x = -hx;
            vel.x = vel.x.max(0.0);
        }
        if pos.y > hy {
            pos.y = hy;
            vel.y = vel.y.min(0.0);
        } else if pos.y < -hy {
            pos.y = -hy;
            vel.y = vel.y.max(0.0);
        }
        (pos, vel)
    }

    fn update_containment(&mut self) {
        let r = self.params.cz_radius;
        self.scratch_pos.clear();
        self.scratch_pos.extend(self.herders.iter().map(|h| h.pos));
        for i in 0..self.targets.len() {
            let t = self.targets[i];
            let inside = t.pos.length() <= r;
            self.targets[i].settling = inside
                && !t.contained
                && predicted_rest_point(t.pos, t.vel, &self.scratch_pos, &self.params).length() <= r - self.params.settle_margin;
            let still = t.vel.length() < self.params.contained_speed;
            let now = inside && (still || (self.params.containment_latches && t.contained));
            if now && !t.contained {
                self.targets[i].contained = true;
                // One event per stay in the CZ (a TA that speeds up inside and slows again
                // is contained again, not a second time).
                if !std::mem::replace(&mut self.been_contained[i], true) {
                    self.emit(Event::Contained { target: i });
                }
            } else if !now && t.contained {
                self.targets[i].contained = false;
            }
            if !inside && std::mem::take(&mut self.been_contained[i]) {
                self.emit(Event::Escaped { target: i });
            }
        }
    }

    fn update_engagement(&mut self) {
        let n_t = self.targets.len();
        let r2 = self.params.engagement_radius * self.params.engagement_radius;
        for h in 0..self.herders.len() {
            for t in 0..n_t {
                let now = (self.herders[h].pos - self.targets[t].pos).length_squared() < r2;
                let was = &mut self.engaged[h * n_t + t];
                if now != *was {
                    *was = now;
                    let (herder, target) = (h, t);
                    self.emit(if now {
                        Event::EngagementStarted { herder, target }
                    } else {
                        Event::EngagementEnded { herder, target }
                    });
                }
            }
        }
    }
}
