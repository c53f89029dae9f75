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
        let scene = Scene { herders: &herders, targets: &targets, me: 1, tick: 0, cz_radius: 4.0, chasing: &[] };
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
}
