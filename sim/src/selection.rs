//! Target selection: which TA an artificial herder chases (SPEC §5.1, table 6.1).
//!
//! Every policy sits behind [`TargetSelector`]. The herder's controller owns the timing
//! (a decision every 0.25 s, a 1 s pause after its target is contained) and step 3 of
//! table 6.1 (a contained target is dropped); a selector implements steps 1 and 2.

use crate::controller::AaController;
use crate::geom::angular_distance;
use crate::params::SelectionParams;
use crate::world::{Herder, TargetAgent};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// What a selector sees at decision time: the whole field ("global information", ch. 6).
#[derive(Clone, Copy, Debug)]
pub struct Scene<'a> {
    /// Every herder, the deciding one at index `me`.
    pub herders: &'a [Herder],
    /// Every TA slot of the trial.
    pub targets: &'a [TargetAgent],
    /// Index of the deciding herder in `herders`.
    pub me: usize,
    /// Simulation tick of the decision.
    pub tick: u64,
    /// Radius of the CZ, m.
    pub cz_radius: f64,
    /// Each herder's current target as the world knows it (AAs; `None` for humans), or
    /// empty where the caller does not know. Heuristics ignore it; a planner uses it to
    /// predict the other herders.
    pub chasing: &'a [Option<usize>],
    /// Each AA's controller (decision clock, heading rate, target) as the world holds it
    /// at this decision (`None` for humans), or empty where the caller does not know. A
    /// planner rolls the world out from it ([`crate::World::resume_from`]).
    pub controllers: &'a [Option<AaController>],
}

impl Scene<'_> {
    /// Distance from TA `t` to the nearest herder other than `me` (infinite when alone).
    pub fn distance_to_others(&self, t: usize) -> f64 {
        let p = self.targets[t].pos;
        self.herders
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != self.me)
            .map(|(_, h)| (h.pos - p).length())
            .fold(f64::INFINITY, f64::min)
    }

    /// Distance from TA `t` to the deciding herder.
    pub fn distance_to_me(&self, t: usize) -> f64 {
        (self.herders[self.me].pos - self.targets[t].pos).length()
    }

    /// Indices of the TAs not contained.
    pub fn uncontained(&self) -> impl Iterator<Item = usize> + '_ {
        self.targets.iter().enumerate().filter(|(_, t)| !t.contained).map(|(i, _)| i)
    }
}

/// A target-selection policy. `choose` is called at every decision time with the
/// herder's current target (never a contained one) and returns the new one.
pub trait TargetSelector: Send {
    /// Short name for provenance and logs (`sca`, `onnx:models/hs-drl.onnx`, ...).
    fn name(&self) -> String;
    /// The TA to chase from now on, or `None` to stand still.
    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize>;
    /// A failure of the last `choose` (which then returned `current`), taken once. The
    /// world turns it into [`crate::Event::SelectorFailed`]; heuristics never fail.
    fn take_error(&mut self) -> Option<String> {
        None
    }
    /// How many times `choose` has run the policy itself (a network's inference), for a
    /// selector that skips that work on some calls (a `corral-obs-v2` model between its
    /// decision events); `None` where every call decides. A plain count: whoever times
    /// the calls (the server) tells the two kinds apart by it.
    fn inferences(&self) -> Option<u64> {
        None
    }
    /// Whether the world's progress watchdog guards this selector (learned and planning
    /// ones; `SelectionParams::watchdog_s`): while the field makes no progress it gives way
    /// to SCA. Heuristics are not guarded. A wrapper forwards its inner selector's answer.
    fn guarded(&self) -> bool {
        false
    }
}

/// The five heuristic policies of ch. 6.1.1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyKind {
    /// Successive collinear angle: closest in angular distance, collinear rule.
    Sca,
    /// Successive collinear distance: closest in Euclidean distance, collinear rule.
    Scd,
    /// Successive angle: SCA without the collinear rule.
    Sa,
    /// Successive distance: SCD without the collinear rule.
    Sd,
    /// Furthest from the CZ first.
    Dcz,
}

impl PolicyKind {
    /// All five, in the thesis' order.
    pub const ALL: [PolicyKind; 5] = [Self::Sca, Self::Scd, Self::Sa, Self::Sd, Self::Dcz];

    /// The lowercase name used on the command line and in logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sca => "sca",
            Self::Scd => "scd",
            Self::Sa => "sa",
            Self::Sd => "sd",
            Self::Dcz => "dcz",
        }
    }

    fn collinear(self) -> bool {
        matches!(self, Self::Sca | Self::Scd)
    }
}

impl fmt::Display for PolicyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An unknown policy name.
#[derive(Debug, thiserror::Error)]
#[error("unknown policy `{0}`: expected one of sca, scd, sa, sd, dcz")]
pub struct UnknownPolicy(pub String);

impl FromStr for PolicyKind {
    type Err = UnknownPolicy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.as_str().eq_ignore_ascii_case(s.trim())).ok_or_else(|| UnknownPolicy(s.to_string()))
    }
}

/// A heuristic policy (SCA, SCD, SA, SD or DCZ) as a [`TargetSelector`].
#[derive(Clone, Debug)]
pub struct Heuristic {
    /// Which of the five.
    pub kind: PolicyKind,
    /// Collinear threshold, radians.
    collinear_rad: f64,
    /// Skip settling TAs (`SelectionParams::release_settling`).
    pub(crate) skip_settling: bool,
    /// `SelectionParams::collinear_own_only`.
    collinear_own_only: bool,
}

impl Heuristic {
    /// The policy `kind` with the thresholds of `params`.
    pub fn new(kind: PolicyKind, params: &SelectionParams) -> Self {
        Self {
            kind,
            collinear_rad: params.collinear_deg.to_radians(),
            skip_settling: params.release_settling,
            collinear_own_only: params.collinear_own_only,
        }
    }

    /// Step 1's ordering key: smaller is preferred.
    fn key(&self, scene: &Scene, t: usize) -> f64 {
        let me = scene.herders[scene.me].pos;
        let p = scene.targets[t].pos;
        match self.kind {
            PolicyKind::Sca | PolicyKind::Sa => angular_distance(p, me),
            PolicyKind::Scd | PolicyKind::Sd => (p - me).length(),
            PolicyKind::Dcz => -p.length(),
        }
    }
}

/// The first index minimising `key` (ties go to the lower index: deterministic).
pub(crate) fn argmin(items: impl Iterator<Item = usize>, mut key: impl FnMut(usize) -> f64) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for i in items {
        let k = key(i);
        if best.is_none_or(|(_, b)| k < b) {
            best = Some((i, k));
        }
    }
    best.map(|(i, _)| i)
}

impl TargetSelector for Heuristic {
    fn name(&self) -> String {
        self.kind.as_str().to_string()
    }

    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        // TAs still to herd: not contained (nor settling, when those count as done).
        let open = || scene.uncontained().filter(|&t| !(self.skip_settling && scene.targets[t].settling));
        // ... and not closer to another herder.
        let mine = |t: &usize| scene.distance_to_me(*t) <= scene.distance_to_others(*t);
        let selected = match current {
            Some(c) => c,
            None => {
                let own = argmin(open().filter(mine), |t| self.key(scene, t));
                // All closer to the other herder: take the one furthest from it.
                own.or_else(|| argmin(open(), |t| -scene.distance_to_others(t)))?
            }
        };
        if !self.kind.collinear() {
            return Some(selected);
        }
        // Step 2: among TAs collinear with the selection (seen from the CZ), the one
        // furthest from the CZ goes first (all uncontained TAs, as table 6.1 says, or only
        // this herder's own with `collinear_own_only`).
        // Inside the CZ a bearing means little: such TAs neither group nor get regrouped
        // (a target coasting through the centre is not dropped for a far one). [decision]
        let at = scene.targets[selected].pos;
        let cz = scene.cz_radius;
        if at.length() <= cz {
            return Some(selected);
        }
        let group = open().filter(|&t| {
            let p = scene.targets[t].pos;
            t == selected
                || ((!self.collinear_own_only || mine(&t)) && p.length() > cz && angular_distance(p, at) <= self.collinear_rad)
        });
        argmin(group, |t| -scene.targets[t].pos.length())
    }
}
