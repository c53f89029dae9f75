//! What a learned target-selection policy sees and may do (SPEC §6): one fixed-size
//! observation for 2 herders + 5 TAs, and an action mask. The trainer (Python, through
//! the bindings) and the server's ONNX selector both encode through here, so a model
//! sees in deployment exactly what it saw in training. The layout is versioned and
//! written into every model's card ([`ObservationLayout`]); a model whose card names
//! another layout is refused at load.
//!
//! Layout `corral-obs-v1` (45 `f32`), field frame with the CZ at the origin:
//! - `me.{x,y,vx,vy}`: the deciding herder;
//! - `other.{x,y,vx,vy,present}`: the other herder (zeros and `present = 0` when alone);
//! - `ta{k}.{x,y,vx,vy,present,contained}` for k = 1..5 (absent slots all zero;
//!   `contained` is 1 for a contained TA and for one settling to rest in the CZ);
//! - `current.{none,ta1..ta5}`: one-hot of the herder's current target.
//!
//! Positions are divided by the field's half width, velocities by [`VELOCITY_SCALE`].
//! Actions: 0 = no target, k = TA k (1-based). Action 0 is always allowed; k only when
//! TA k exists and is neither contained nor settling in the CZ.

use crate::selection::Scene;
use serde::{Deserialize, Serialize};

/// Herder slots in the layout (the deciding one and one other).
pub const MAX_HERDERS: usize = 2;
/// TA slots in the layout.
pub const MAX_TARGETS: usize = 5;
/// Actions: none + one per TA slot.
pub const N_ACTIONS: usize = MAX_TARGETS + 1;
/// Features per TA slot.
const TA_FEATURES: usize = 6;
/// Length of an observation.
pub const OBS_DIM: usize = 4 + 5 + MAX_TARGETS * TA_FEATURES + N_ACTIONS;
/// Name of this layout, stored in model cards.
pub const LAYOUT_VERSION: &str = "corral-obs-v1";
/// Velocities are divided by this, m/s (herders walk at ~ 5–10 m/s, TAs rarely faster).
pub const VELOCITY_SCALE: f64 = 10.0;

/// One observation.
pub type Observation = [f32; OBS_DIM];
/// One action mask: `mask[a]` is true when action `a` is allowed.
pub type ActionMask = [bool; N_ACTIONS];

/// The layout as stored in a model card.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservationLayout {
    /// [`LAYOUT_VERSION`].
    pub version: String,
    /// Length of the observation vector.
    pub dim: usize,
    /// One name per feature, in order.
    pub features: Vec<String>,
    /// Positions are divided by this, m.
    pub position_scale: f64,
    /// Velocities are divided by this, m/s.
    pub velocity_scale: f64,
    /// Number of actions, and what each means.
    pub actions: Vec<String>,
    /// `corral-obs-v2` only: the "keep or switch" check comes this often, s of simulated
    /// time ([`v2::EventClock`]); absent means [`v2::DECISION_PERIOD_S`] (cards written
    /// before the setting existed). [`v2::check_period`] bounds it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decision_period_s: Option<f64>,
}

impl ObservationLayout {
    /// The layout this build encodes, for a field of half width `half_width`.
    pub fn current(half_width: f64) -> Self {
        let mut features: Vec<String> = ["x", "y", "vx", "vy"].iter().map(|f| format!("me.{f}")).collect();
        features.extend(["x", "y", "vx", "vy", "present"].iter().map(|f| format!("other.{f}")));
        for k in 1..=MAX_TARGETS {
            features.extend(["x", "y", "vx", "vy", "present", "contained"].iter().map(|f| format!("ta{k}.{f}")));
        }
        features.push("current.none".into());
        features.extend((1..=MAX_TARGETS).map(|k| format!("current.ta{k}")));
        let mut actions = vec!["none".to_string()];
        actions.extend((1..=MAX_TARGETS).map(|k| format!("ta{k}")));
        Self {
            version: LAYOUT_VERSION.into(),
            dim: OBS_DIM,
            features,
            position_scale: half_width,
            velocity_scale: VELOCITY_SCALE,
            actions,
            decision_period_s: None,
        }
    }
}

/// Encodes what `scene.me` sees, with `current` its current target. Herders beyond the
/// second and TAs beyond the fifth are not seen (the layout has no slot for them).
pub fn encode(scene: &Scene, current: Option<usize>, half_width: f64) -> Observation {
    let mut o = [0f32; OBS_DIM];
    let p = |v: f64| (v / half_width) as f32;
    let v = |v: f64| (v / VELOCITY_SCALE) as f32;
    let me = &scene.herders[scene.me];
    o[0..4].copy_from_slice(&[p(me.pos.x), p(me.pos.y), v(me.vel.x), v(me.vel.y)]);
    if let Some(other) = scene.herders.iter().enumerate().find(|(i, _)| *i != scene.me).map(|(_, h)| h) {
        o[4..9].copy_from_slice(&[p(other.pos.x), p(other.pos.y), v(other.vel.x), v(other.vel.y), 1.0]);
    }
    for (k, t) in scene.targets.iter().take(MAX_TARGETS).enumerate() {
        let base = 9 + k * TA_FEATURES;
        o[base..base + TA_FEATURES].copy_from_slice(&[
            p(t.pos.x),
            p(t.pos.y),
            v(t.vel.x),
            v(t.vel.y),
            1.0,
            if done(t) { 1.0 } else { 0.0 },
        ]);
    }
    let action = current.filter(|&t| t < MAX_TARGETS).map_or(0, |t| t + 1);
    o[OBS_DIM - N_ACTIONS + action] = 1.0;
    o
}

/// The allowed actions in `scene`: none, and every present TA not contained.
pub fn mask(scene: &Scene) -> ActionMask {
    let mut m = [false; N_ACTIONS];
    m[0] = true;
    for (k, t) in scene.targets.iter().take(MAX_TARGETS).enumerate() {
        m[k + 1] = !done(t);
    }
    m
}

/// Contained, or settling in the CZ: no policy may pick it (the world would drop it
/// at once and pause, SPEC §5.1 step 3).
fn done(t: &crate::world::TargetAgent) -> bool {
    t.contained || t.settling
}

/// The TA an action means (`None` for action 0 or out of range).
pub fn action_target(action: usize) -> Option<usize> {
    (1..N_ACTIONS).contains(&action).then(|| action - 1)
}

/// The allowed action with the highest logit (ties: the lowest action). Action 0 is
/// always allowed, so there is always an answer; NaN logits never win.
pub fn masked_argmax(logits: &[f32], mask: &ActionMask) -> usize {
    let mut best = 0;
    let mut best_v = f32::NEG_INFINITY;
    for (a, (&l, &ok)) in logits.iter().zip(mask).enumerate() {
        if ok && l > best_v {
            best = a;
            best_v = l;
        }
    }
    best
}

/// Layout `corral-obs-v2` and its decision events (issue 16).
///
/// A v2 policy decides at *events* only: when its herder has no target (at the start,
/// after a release, after the shared-target rule dropped it), when a contained TA has
/// escaped the CZ since the last check, and otherwise every [`v2::DECISION_PERIOD_S`]
/// ("keep or switch"). At any other 0.25 s decision tick of the world it keeps its
/// target. [`v2::EventClock`] is that rule; the training environment
/// ([`crate::event_env`]) and the ONNX selector ([`crate::onnx`]) both run it, on the
/// same scenes, so a model decides in a room exactly when it decided in training.
///
/// 88 `f32`, field frame with the CZ at the origin, positions / half width, velocities /
/// [`VELOCITY_SCALE`], angles as (cos, sin):
/// - 18 global: `me.{x,y,vx,vy,cos_h,sin_h}`, `other.{x,y,vx,vy,cos_h,sin_h,present,idle}`
///   (`idle`: present and chasing nothing), `current.none`, `open` (TAs still to herd / 5),
///   `event.{no_target,escape}` (both 0: the periodic check);
/// - per TA slot (5 x 14), the slots **sorted**: TAs still to herd first, nearest to me
///   first, then done ones, then absent ones: `present`, `done` (contained or settling),
///   `d_me`, `dir_me.{cos,sin}` (bearing from me), `d_other` (2 when alone), `d_cz`,
///   `dir_cz.{cos,sin}` (bearing from the CZ), `angle_me` (angle between the TA and me
///   seen from the CZ / pi, SCA's key), `vx`, `vy`, `mine` (my current target),
///   `partners` (the other herder's current target, as the world knows it).
///
/// Actions: 0 = no target (allowed only when no TA is), k = the TA in sorted slot k.
pub mod v2 {
    use super::{ActionMask, MAX_TARGETS, N_ACTIONS, ObservationLayout, VELOCITY_SCALE};
    use crate::geom::angular_distance;
    use crate::selection::Scene;

    /// Name of this layout, stored in model cards.
    pub const LAYOUT_VERSION: &str = "corral-obs-v2";
    /// Global features.
    pub const GLOBAL: usize = 18;
    /// Features per TA slot.
    pub const TA_FEATURES: usize = 14;
    /// Length of an observation.
    pub const OBS_DIM: usize = GLOBAL + MAX_TARGETS * TA_FEATURES;
    /// The "keep or switch" check comes this often, s of simulated time, unless the
    /// model's card says otherwise ([`super::ObservationLayout::decision_period_s`]).
    pub const DECISION_PERIOD_S: f64 = 2.0;
    /// The shortest check period a card may name, s: the world's decision tick (a check
    /// comes only at one).
    pub const MIN_PERIOD_S: f64 = 0.25;
    /// The longest check period a card may name, s.
    pub const MAX_PERIOD_S: f64 = 30.0;

    /// `period_s` if it is a usable check period ([`MIN_PERIOD_S`] ..= [`MAX_PERIOD_S`]),
    /// else a message saying what is allowed.
    pub fn check_period(period_s: f64) -> Result<f64, String> {
        if period_s.is_finite() && (MIN_PERIOD_S..=MAX_PERIOD_S).contains(&period_s) {
            Ok(period_s)
        } else {
            Err(format!(
                "decision_period_s {period_s} is not a usable keep-or-switch period: it must be {MIN_PERIOD_S} to {MAX_PERIOD_S} s"
            ))
        }
    }

    /// One observation.
    pub type Observation = [f32; OBS_DIM];

    /// Why a v2 policy decides now.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum Reason {
        /// Its herder has no target (the start, a release, a dropped shared target).
        NoTarget,
        /// A contained TA left the CZ since the last check.
        Escape,
        /// The periodic "keep or switch" check.
        Periodic,
    }

    /// When a v2 policy decides. Call [`EventClock::check`] at every decision tick of
    /// the world (every 0.25 s, with the scene and current target the selector gets);
    /// `None` means keep the current target.
    #[derive(Clone, Debug)]
    pub struct EventClock {
        period_ticks: u64,
        last: Option<u64>,
        contained: Vec<bool>,
    }

    impl EventClock {
        /// A clock for a world ticking every `dt` s, checking every [`DECISION_PERIOD_S`].
        pub fn new(dt: f64) -> Self {
            Self::with_period(dt, DECISION_PERIOD_S)
        }

        /// A clock for a world ticking every `dt` s, checking every `period_s` s (bound it
        /// with [`check_period`] first).
        pub fn with_period(dt: f64, period_s: f64) -> Self {
            Self { period_ticks: (period_s / dt).round().max(1.0) as u64, last: None, contained: Vec::new() }
        }

        /// Ticks between two periodic checks.
        pub fn period_ticks(&self) -> u64 {
            self.period_ticks
        }

        /// Whether the policy decides at this decision tick, and why.
        pub fn check(&mut self, scene: &Scene, current: Option<usize>) -> Option<Reason> {
            let escaped = scene.targets.iter().enumerate().any(|(i, t)| !t.contained && self.contained.get(i) == Some(&true));
            self.contained.clear();
            self.contained.extend(scene.targets.iter().map(|t| t.contained));
            let done = current.is_none_or(|c| scene.targets.get(c).is_none_or(|t| t.contained || t.settling));
            let reason = if done {
                Some(Reason::NoTarget)
            } else if escaped {
                Some(Reason::Escape)
            } else if self.last.is_none_or(|l| scene.tick >= l + self.period_ticks) {
                Some(Reason::Periodic)
            } else {
                None
            };
            if reason.is_some() {
                self.last = Some(scene.tick);
            }
            reason
        }
    }

    /// The TA behind each sorted slot (`None`: an empty slot).
    pub type Slots = [Option<usize>; MAX_TARGETS];

    fn done(t: &crate::world::TargetAgent) -> bool {
        t.contained || t.settling
    }

    /// The slot order: TAs to herd (nearest to me first), then done ones, then none.
    pub fn slots(scene: &Scene) -> Slots {
        let mut idx: Vec<usize> = (0..scene.targets.len()).collect();
        idx.sort_by(|&a, &b| {
            let key = |t: usize| (done(&scene.targets[t]), scene.distance_to_me(t));
            let (da, xa) = key(a);
            let (db, xb) = key(b);
            da.cmp(&db).then(xa.total_cmp(&xb)).then(a.cmp(&b))
        });
        let mut out = [None; MAX_TARGETS];
        for (o, t) in out.iter_mut().zip(idx) {
            *o = Some(t);
        }
        out
    }

    /// Encodes what `scene.me` sees with `current` its target (see the module doc).
    pub fn encode(scene: &Scene, current: Option<usize>, reason: Reason, half_width: f64) -> (Observation, Slots) {
        let mut o = [0f32; OBS_DIM];
        let p = |v: f64| (v / half_width) as f32;
        let v = |v: f64| (v / VELOCITY_SCALE) as f32;
        let me = &scene.herders[scene.me];
        o[0..6].copy_from_slice(&[
            p(me.pos.x),
            p(me.pos.y),
            v(me.vel.x),
            v(me.vel.y),
            me.heading.cos() as f32,
            me.heading.sin() as f32,
        ]);
        let other = scene.herders.iter().enumerate().find(|(i, _)| *i != scene.me);
        let partners = other.and_then(|(i, _)| scene.chasing.get(i).copied().flatten());
        if let Some((_, h)) = other {
            o[6..14].copy_from_slice(&[
                p(h.pos.x),
                p(h.pos.y),
                v(h.vel.x),
                v(h.vel.y),
                h.heading.cos() as f32,
                h.heading.sin() as f32,
                1.0,
                if partners.is_none() { 1.0 } else { 0.0 },
            ]);
        }
        o[14] = if current.is_none() { 1.0 } else { 0.0 };
        o[15] = scene.targets.iter().filter(|t| !done(t)).count() as f32 / MAX_TARGETS as f32;
        o[16] = if reason == Reason::NoTarget { 1.0 } else { 0.0 };
        o[17] = if reason == Reason::Escape { 1.0 } else { 0.0 };
        let slots = slots(scene);
        for (k, t) in slots.iter().enumerate() {
            let Some(t) = *t else { continue };
            let ta = &scene.targets[t];
            let d = ta.pos - me.pos;
            let dm = d.length();
            let (cm, sm) = if dm > 1e-9 { (d.x / dm, d.y / dm) } else { (0.0, 0.0) };
            let dc = ta.pos.length();
            let (cc, sc) = if dc > 1e-9 { (ta.pos.x / dc, ta.pos.y / dc) } else { (0.0, 0.0) };
            let d_other = other.map_or(2.0, |(_, h)| p((h.pos - ta.pos).length()));
            let base = GLOBAL + k * TA_FEATURES;
            o[base..base + TA_FEATURES].copy_from_slice(&[
                1.0,
                if done(ta) { 1.0 } else { 0.0 },
                p(dm),
                cm as f32,
                sm as f32,
                d_other,
                p(dc),
                cc as f32,
                sc as f32,
                (angular_distance(ta.pos, me.pos) / std::f64::consts::PI) as f32,
                v(ta.vel.x),
                v(ta.vel.y),
                if current == Some(t) { 1.0 } else { 0.0 },
                if partners == Some(t) { 1.0 } else { 0.0 },
            ]);
        }
        (o, slots)
    }

    /// The allowed actions: every slot holding a TA still to herd; "none" only when
    /// there is no such TA.
    pub fn mask(scene: &Scene, slots: &Slots) -> ActionMask {
        let mut m = [false; N_ACTIONS];
        for (k, t) in slots.iter().enumerate() {
            m[k + 1] = t.is_some_and(|t| !done(&scene.targets[t]));
        }
        m[0] = !m[1..].iter().any(|&a| a);
        m
    }

    /// The TA an action means under `slots` (`None` for action 0, an empty slot or out
    /// of range).
    pub fn action_target(action: usize, slots: &Slots) -> Option<usize> {
        (1..N_ACTIONS).contains(&action).then(|| slots[action - 1]).flatten()
    }

    /// The action that picks TA `target` (0 for none or a TA in no slot).
    pub fn target_action(target: Option<usize>, slots: &Slots) -> usize {
        target.and_then(|t| slots.iter().position(|&s| s == Some(t))).map_or(0, |k| k + 1)
    }

    /// The v2 layout as stored in a model card.
    pub fn layout(half_width: f64) -> ObservationLayout {
        let mut features: Vec<String> = ["x", "y", "vx", "vy", "cos_h", "sin_h"].iter().map(|f| format!("me.{f}")).collect();
        features.extend(["x", "y", "vx", "vy", "cos_h", "sin_h", "present", "idle"].iter().map(|f| format!("other.{f}")));
        features.extend(["current.none", "open", "event.no_target", "event.escape"].map(String::from));
        for k in 1..=MAX_TARGETS {
            features.extend(
                [
                    "present",
                    "done",
                    "d_me",
                    "dir_me.cos",
                    "dir_me.sin",
                    "d_other",
                    "d_cz",
                    "dir_cz.cos",
                    "dir_cz.sin",
                    "angle_me",
                    "vx",
                    "vy",
                    "mine",
                    "partners",
                ]
                .iter()
                .map(|f| format!("slot{k}.{f}")),
            );
        }
        let mut actions = vec!["none".to_string()];
        actions.extend((1..=MAX_TARGETS).map(|k| format!("slot{k}")));
        ObservationLayout {
            version: LAYOUT_VERSION.into(),
            dim: OBS_DIM,
            features,
            position_scale: half_width,
            velocity_scale: VELOCITY_SCALE,
            actions,
            decision_period_s: Some(DECISION_PERIOD_S),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Herder, HerderKind, TargetAgent};
    use glam::DVec2;

    fn herder(x: f64, y: f64) -> Herder {
        Herder { kind: HerderKind::Artificial, pos: DVec2::new(x, y), heading: 0.0, vel: DVec2::new(1.0, -2.0) }
    }

    #[test]
    fn layout_names_every_feature() {
        let l = ObservationLayout::current(60.0);
        assert_eq!(l.features.len(), OBS_DIM);
        assert_eq!(l.actions.len(), N_ACTIONS);
        assert_eq!(l.features[9], "ta1.x");
        assert_eq!(l.features[OBS_DIM - 1], "current.ta5");
    }

    #[test]
    fn encodes_me_other_targets_and_current() {
        let herders = [herder(30.0, 0.0), herder(-60.0, 6.0)];
        let targets = [
            TargetAgent { pos: DVec2::new(6.0, -12.0), vel: DVec2::ZERO, contained: false, settling: false },
            TargetAgent { pos: DVec2::new(0.0, 1.0), vel: DVec2::ZERO, contained: true, settling: false },
        ];
        let scene =
            Scene { herders: &herders, targets: &targets, me: 1, tick: 0, cz_radius: 4.0, chasing: &[], controllers: &[] };
        let o = encode(&scene, Some(0), 60.0);
        assert_eq!(&o[0..4], &[-1.0, 0.1, 0.1, -0.2]);
        assert_eq!(&o[4..9], &[0.5, 0.0, 0.1, -0.2, 1.0]);
        assert_eq!(&o[9..15], &[0.1, -0.2, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(o[15 + 5], 1.0, "ta2 contained");
        assert!(o[21..39].iter().all(|&v| v == 0.0), "absent slots are zero");
        assert_eq!(&o[39..45], &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(mask(&scene), [true, true, false, false, false, false]);
    }

    #[test]
    fn masked_argmax_never_picks_a_masked_action() {
        let m = [true, false, true, false, false, false];
        assert_eq!(masked_argmax(&[0.0, 9.0, 1.0, 9.0, 9.0, 9.0], &m), 2);
        assert_eq!(masked_argmax(&[f32::NAN; 6], &m), 0);
        assert_eq!(action_target(0), None);
        assert_eq!(action_target(3), Some(2));
        assert_eq!(action_target(6), None);
    }

    #[test]
    fn v2_sorts_slots_encodes_relations_and_masks() {
        let herders = [herder(30.0, 0.0), herder(-30.0, 0.0)];
        let targets = [
            TargetAgent { pos: DVec2::new(-20.0, 0.0), vel: DVec2::ZERO, contained: false, settling: false },
            TargetAgent { pos: DVec2::new(0.0, 1.0), vel: DVec2::ZERO, contained: true, settling: false },
            TargetAgent { pos: DVec2::new(20.0, 0.0), vel: DVec2::new(1.0, 0.0), contained: false, settling: false },
        ];
        let chasing = [Some(2), Some(0)];
        let scene =
            Scene { herders: &herders, targets: &targets, me: 0, tick: 0, cz_radius: 4.0, chasing: &chasing, controllers: &[] };
        let (o, slots) = v2::encode(&scene, Some(2), v2::Reason::Periodic, 60.0);
        let l = v2::layout(60.0);
        assert_eq!(l.features.len(), v2::OBS_DIM);
        // Nearest open TA first (ta3 at 10 m), then ta1 (50 m), then the contained ta2.
        assert_eq!(slots, [Some(2), Some(0), Some(1), None, None]);
        let f = |name: &str| o[l.features.iter().position(|x| x == name).unwrap()];
        assert!((f("slot1.d_me") - 10.0 / 60.0).abs() < 1e-6);
        assert_eq!(f("slot1.dir_me.cos"), -1.0);
        assert_eq!(f("slot1.mine"), 1.0);
        assert_eq!(f("slot2.partners"), 1.0, "the other herder chases ta1");
        assert_eq!(f("slot3.done"), 1.0);
        assert_eq!(f("slot4.present"), 0.0);
        assert_eq!(f("other.idle"), 0.0);
        assert_eq!(f("me.cos_h"), 1.0);
        assert!((f("open") - 0.4).abs() < 1e-6);
        let m = v2::mask(&scene, &slots);
        assert_eq!(m, [false, true, true, false, false, false], "none only when nothing is left");
        assert_eq!(v2::action_target(2, &slots), Some(0));
        assert_eq!(v2::target_action(Some(0), &slots), 2);
        assert_eq!(v2::target_action(None, &slots), 0);
    }

    #[test]
    fn v2_decides_at_events_only() {
        let herders = [herder(30.0, 0.0)];
        let mut targets = vec![TargetAgent { pos: DVec2::new(1.0, 0.0), vel: DVec2::ZERO, contained: true, settling: false }; 2];
        targets[1].contained = false;
        let mut clock = v2::EventClock::new(0.02);
        let at = |tick: u64, t: &[TargetAgent]| {
            let t = t.to_vec();
            move |clock: &mut v2::EventClock, cur| {
                clock.check(
                    &Scene { herders: &herders, targets: &t, me: 0, tick, cz_radius: 4.0, chasing: &[], controllers: &[] },
                    cur,
                )
            }
        };
        assert_eq!(at(0, &targets)(&mut clock, None), Some(v2::Reason::NoTarget));
        assert_eq!(at(13, &targets)(&mut clock, Some(1)), None, "keep");
        assert_eq!(at(99, &targets)(&mut clock, Some(1)), None, "keep until 2 s");
        assert_eq!(at(100, &targets)(&mut clock, Some(1)), Some(v2::Reason::Periodic));
        targets[0].contained = false;
        assert_eq!(at(113, &targets)(&mut clock, Some(1)), Some(v2::Reason::Escape));
        assert_eq!(at(125, &targets)(&mut clock, Some(1)), None);
        // A 1 s period: the check comes at 50 ticks of 20 ms.
        let mut fast = v2::EventClock::with_period(0.02, 1.0);
        assert_eq!((fast.period_ticks(), clock.period_ticks()), (50, 100));
        assert_eq!(at(0, &targets)(&mut fast, None), Some(v2::Reason::NoTarget));
        assert_eq!(at(49, &targets)(&mut fast, Some(1)), None, "keep until 1 s");
        assert_eq!(at(50, &targets)(&mut fast, Some(1)), Some(v2::Reason::Periodic));
        assert_eq!(at(100, &targets)(&mut fast, Some(1)), Some(v2::Reason::Periodic));
        assert!(v2::check_period(0.25).is_ok() && v2::check_period(30.0).is_ok());
        assert!(
            v2::check_period(0.2).is_err() && v2::check_period(f64::NAN).is_err() && v2::check_period(f64::INFINITY).is_err()
        );
    }
}
