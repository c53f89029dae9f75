//! The artificial herder's controller: the decision clock of table 6.1 (a decision every
//! `decision_period`, restarted after the pause that follows a released target) and one
//! tick of the DPMP heading dynamics (eq. 6.1) with the stopping rule.
//!
//! One implementation for every AA: [`World`](crate::World) runs one per AA slot, and
//! `corral bot` runs one from the protocol's snapshots. It takes plain state (tick numbers,
//! herder positions, TA states) and returns a heading and a velocity; the target selector
//! stays with the caller, which asks it when [`AaController::decision_due`] and reports
//! the choice with [`AaController::decided`].

use crate::dpmp::{heading_terms, predicted_rest_point};
use crate::geom::{direction, wrap};
use crate::params::{DpmpParams, SelectionParams, WorldParams};
use crate::world::TargetAgent;
use glam::DVec2;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// When an AA decides: at ticks `anchor + ceil(k * period_ticks)`, k = 0, 1, 2, ...
/// (fractional periods: 0.25 s at 50 Hz is 12.5 ticks, so decisions fall 13, 12, 13, ...
/// ticks apart), with `anchor` 0 at the start and the end of the pause after a release.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionClock {
    /// Decisions taken since `anchor`.
    decisions: u64,
    /// Tick the clock restarted from (0, or the end of the last pause).
    anchor: u64,
    /// Decision period in ticks (fractional).
    period_ticks: f64,
    /// Pause after a release, ticks.
    pause_ticks: u64,
}

impl DecisionClock {
    /// A clock at tick 0 for a world ticking every `dt` s: the first decision is due at once.
    pub fn new(selection: &SelectionParams, dt: f64) -> Self {
        Self {
            decisions: 0,
            anchor: 0,
            period_ticks: selection.decision_period / dt,
            pause_ticks: (selection.pause_after_containment / dt).round() as u64,
        }
    }

    /// The tick of the next decision.
    pub fn next_tick(&self) -> u64 {
        self.anchor + ((self.decisions as f64) * self.period_ticks - 1e-9).ceil().max(0.0) as u64
    }

    /// Whether a decision is due at `tick` (a late caller, one that skipped ticks, still
    /// gets it).
    pub fn due(&self, tick: u64) -> bool {
        tick >= self.next_tick()
    }

    /// A decision was taken at `tick`: the next falls at the first clock tick after it.
    /// Idempotent within a tick.
    pub fn decided(&mut self, tick: u64) {
        while self.next_tick() <= tick {
            self.decisions += 1;
        }
    }

    /// The target was released at `tick`: no decision before the pause is over, then the
    /// clock runs again from there. Idempotent within a tick.
    pub fn restart(&mut self, tick: u64) {
        self.anchor = tick + self.pause_ticks;
        self.decisions = 0;
    }

    /// The decision period, ticks.
    pub fn period_ticks(&self) -> f64 {
        self.period_ticks
    }

    /// The pause after a release, ticks.
    pub fn pause_ticks(&self) -> u64 {
        self.pause_ticks
    }
}

/// What one tick of the controller gives: where the AA faces and how it moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steer {
    /// Heading after the tick, radians from +y clockwise (wrapped).
    pub heading: f64,
    /// Velocity for the tick: `v0` along `heading`, or zero (no target, or the stopping
    /// rule holds).
    pub velocity: DVec2,
    /// Whether it walks this tick (a human-driven body would hold W).
    pub walking: bool,
}

/// The model's state of one artificial herder: decision clock, heading rate and target.
#[derive(Clone, Debug, PartialEq)]
pub struct AaController {
    dpmp: DpmpParams,
    clock: DecisionClock,
    /// Heading rate `phi'`, rad/s.
    heading_rate: f64,
    /// Current target (a TA index).
    target: Option<usize>,
    /// Stall relief (`DpmpParams::stall_relief_s`, set by the world): contained TAs are not
    /// obstacles near the zone.
    relieved: bool,
    /// The heading noise's generator (`DpmpParams::heading_noise`), once seeded.
    noise: Option<Pcg64Mcg>,
}

impl AaController {
    /// A controller at tick 0, at rest, without a target, for a world ticking every `dt` s.
    pub fn new(dpmp: DpmpParams, selection: &SelectionParams, dt: f64) -> Self {
        Self { dpmp, clock: DecisionClock::new(selection, dt), heading_rate: 0.0, target: None, relieved: false, noise: None }
    }

    /// Seeds the heading noise (`DpmpParams::heading_noise`; without it, or at 0, the
    /// controller is noiseless). `World` seeds each slot from the trial's seed.
    pub fn seed_noise(&mut self, seed: u64) {
        self.noise = (self.dpmp.heading_noise > 0.0).then(|| Pcg64Mcg::seed_from_u64(seed));
    }

    /// Stall relief on or off (`World` sets it before each step from its watchdog, for a
    /// controller whose `DpmpParams::stall_relief_s` is on).
    pub fn set_relieved(&mut self, relieved: bool) {
        self.relieved = relieved && self.dpmp.stall_relief_s > 0.0;
    }

    /// The navigation parameters.
    pub fn dpmp(&self) -> &DpmpParams {
        &self.dpmp
    }
    /// The decision clock.
    pub fn clock(&self) -> &DecisionClock {
        &self.clock
    }
    /// The current target.
    pub fn target(&self) -> Option<usize> {
        self.target
    }
    /// The heading rate `phi'`, rad/s.
    pub fn heading_rate(&self) -> f64 {
        self.heading_rate
    }

    /// Whether the selector is to be asked at `tick`.
    pub fn decision_due(&self, tick: u64) -> bool {
        self.clock.due(tick)
    }

    /// The selector was asked at `tick` and chose `target` (`None`: stand idle until the
    /// next decision). Advances the clock past `tick`; idempotent within a tick.
    pub fn decided(&mut self, tick: u64, target: Option<usize>) {
        self.clock.decided(tick);
        self.target = target;
    }

    /// Table 6.1 step 3: the target is done (contained, or settling where that counts).
    /// Drops it and restarts the decision clock after the pause; returns the dropped
    /// target. Idempotent within a tick.
    pub fn release(&mut self, tick: u64) -> Option<usize> {
        self.clock.restart(tick);
        self.target.take()
    }

    /// One tick of `world.dt` for the AA in herder slot `me` facing `heading`: eq. 6.1
    /// integrated semi-implicitly (rate, then heading), towards the current target and
    /// away from every other TA and herder; then the stopping rule (stand while the
    /// target's predicted rest point lies `stop_margin` inside the CZ edge). Without a
    /// target it stands and its turn rate decays. `herders` are every herder's positions
    /// (`me`'s included) and `targets` every TA, as they are when the AA moves.
    pub fn step(&mut self, me: usize, heading: f64, herders: &[DVec2], targets: &[TargetAgent], world: &WorldParams) -> Steer {
        let dt = world.dt;
        let Some(t) = self.target.filter(|&t| t < targets.len()) else {
            self.heading_rate += -self.dpmp.b * self.heading_rate * dt;
            let heading = wrap(heading + self.heading_rate * dt);
            return Steer { heading, velocity: DVec2::ZERO, walking: false };
        };
        let target = targets[t];
        // Stall relief only where the contained TAs stand between the herder and its goal:
        // a target within `offset` of the zone's edge (its goal point is that close to
        // the contained TAs); a target far out keeps every obstacle, and its trial every bit.
        let relieved = self.relieved && target.pos.length() < world.cz_radius + self.dpmp.offset;
        // While the relief holds, wherever the target is, neither the other herders nor
        // the uncontained TAs are obstacles: two herders that block each other at a wall
        // (each chasing a TA on the other's side), or a herder with resting TAs between it
        // and its target at a wall, would otherwise turn into the wall until the time limit.
        let others = targets
            .iter()
            .enumerate()
            .filter(|(i, ta)| *i != t && !if ta.contained { relieved } else { self.relieved })
            .map(|(_, ta)| ta.pos)
            .chain(herders.iter().enumerate().filter(|(i, _)| *i != me && !self.relieved).map(|(_, p)| *p));
        let terms = heading_terms(herders[me], heading, self.heading_rate, target.pos, others, &self.dpmp, world);
        self.heading_rate += terms.sum() * dt;
        if let Some(rng) = self.noise.as_mut() {
            let n: f64 = StandardNormal.sample(rng);
            self.heading_rate += self.dpmp.heading_noise * dt.sqrt() * n;
        }
        let heading = wrap(heading + self.heading_rate * dt);
        let rest = predicted_rest_point(target.pos, target.vel, herders, world);
        let walking = rest.length() > world.cz_radius - self.dpmp.stop_margin;
        let velocity = if walking { direction(heading) * self.dpmp.v0 } else { DVec2::ZERO };
        Steer { heading, velocity, walking }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dpmp::HeadingTerms;

    fn clock() -> DecisionClock {
        DecisionClock::new(&SelectionParams::default(), WorldParams::default().dt)
    }

    /// The ticks at which a caller asking every tick from `from` to `to` decides.
    fn decision_ticks(c: &mut DecisionClock, from: u64, to: u64) -> Vec<u64> {
        let mut out = Vec::new();
        for tick in from..to {
            if c.due(tick) {
                c.decided(tick);
                out.push(tick);
            }
        }
        out
    }

    #[test]
    fn one_tick_length_everywhere() {
        use crate::params::{TICK_HZ, TICK_MS, TICK_S, TICK_US};
        // Bit for bit the 0.02 every trajectory was computed with.
        assert_eq!(TICK_S.to_bits(), 0.02f64.to_bits());
        assert_eq!(WorldParams::default().dt.to_bits(), TICK_S.to_bits());
        assert_eq!((TICK_HZ, TICK_MS, TICK_US), (50, 20.0, 20_000));
        assert_eq!(TICK_US as f64 / 1e6, TICK_S);
    }

    #[test]
    fn decisions_every_12_5_ticks_from_tick_0() {
        let mut c = clock();
        assert_eq!(c.period_ticks(), 12.5);
        assert_eq!(decision_ticks(&mut c, 0, 101), [0, 13, 25, 38, 50, 63, 75, 88, 100]);
        // 0.25 s on average: 40 decisions in 10 s (500 ticks).
        let mut c = clock();
        assert_eq!(decision_ticks(&mut c, 0, 500).len(), 40);
    }

    #[test]
    fn a_release_pauses_one_second_then_the_clock_runs_from_there() {
        let mut c = clock();
        assert_eq!(c.pause_ticks(), 50);
        decision_ticks(&mut c, 0, 30);
        c.restart(30);
        assert!(!c.due(79), "nothing during the pause");
        assert_eq!(decision_ticks(&mut c, 31, 131), [80, 93, 105, 118, 130]);
    }

    #[test]
    fn decided_and_release_are_idempotent_within_a_tick() {
        let mut c = clock();
        decision_ticks(&mut c, 0, 14);
        let once = c.clone();
        c.decided(13);
        c.decided(13);
        assert_eq!(c, once);
        c.restart(14);
        let once = c.clone();
        c.restart(14);
        assert_eq!(c, once);

        let mut a = AaController::new(DpmpParams::default(), &SelectionParams::default(), WorldParams::default().dt);
        a.decided(0, Some(2));
        assert_eq!(a.release(40), Some(2));
        let once = a.clone();
        assert_eq!(a.release(40), None);
        assert_eq!(a, once);
    }

    #[test]
    fn a_caller_that_skips_ticks_decides_once_and_keeps_the_beat() {
        let mut c = clock();
        c.decided(0);
        assert!(c.due(30), "13 and 25 were missed");
        c.decided(30);
        assert_eq!(c.next_tick(), 38, "back on the 12.5-tick beat, not 30 + 12.5");
    }

    #[test]
    fn the_step_is_eq_6_1_integrated_semi_implicitly_then_the_stopping_rule() {
        let (w, p) = (WorldParams::default(), DpmpParams::default());
        let mut a = AaController::new(p.clone(), &SelectionParams::default(), w.dt);
        let herders = [DVec2::new(-20.0, 10.0), DVec2::new(15.0, -5.0)];
        let ta = |x, y| TargetAgent { pos: DVec2::new(x, y), vel: DVec2::new(0.3, -0.1), contained: false, settling: false };
        let targets = [ta(-10.0, 20.0), ta(25.0, 25.0)];
        a.decided(0, Some(0));
        let (mut phi, mut rate) = (0.7, 0.0);
        for _ in 0..20 {
            let s = a.step(0, phi, &herders, &targets, &w);
            // What World did before the controller moved out of it, written out.
            let others = [targets[1].pos, herders[1]];
            let terms: HeadingTerms = heading_terms(herders[0], phi, rate, targets[0].pos, others.into_iter(), &p, &w);
            rate += terms.sum() * w.dt;
            phi = wrap(phi + rate * w.dt);
            assert_eq!(s.heading.to_bits(), phi.to_bits());
            assert_eq!(a.heading_rate().to_bits(), rate.to_bits());
            assert!(s.walking);
            assert_eq!(s.velocity, direction(phi) * p.v0);
        }
        assert!(rate != 0.0, "it turns");

        // The target's rest point inside the CZ: it stands, still turning.
        let inside = [ta(0.5, 0.5), ta(25.0, 25.0)];
        let s = a.step(0, phi, &herders, &inside, &w);
        assert!(!s.walking);
        assert_eq!(s.velocity, DVec2::ZERO);
        assert_ne!(s.heading, phi);

        // No target: it stands and the turn rate decays by `b`.
        let before = a.heading_rate();
        a.release(21);
        let s = a.step(0, phi, &herders, &targets, &w);
        assert_eq!(a.heading_rate(), before - p.b * before * w.dt);
        assert_eq!(s.heading, wrap(phi + a.heading_rate() * w.dt));
        assert_eq!((s.velocity, s.walking), (DVec2::ZERO, false));
    }
}
