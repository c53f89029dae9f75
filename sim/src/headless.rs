//! Headless trials: build a world from a condition row with every slot an AA, run it to
//! the end, and summarise it (the data behind `corral simulate`).

use crate::conditions::TrialCondition;
use crate::humanlike::{HumanLike, HumanLikeParams, selector_seed};
use crate::params::{DpmpParams, ModelParams};
use crate::selection::TargetSelector;
use crate::world::{Controller, Event, HerderSetup, Outcome, TrialSetup, World};
use serde::{Deserialize, Serialize};

/// One finished trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    /// `trial_id` of the condition row.
    pub trial_id: u32,
    /// Number of TAs.
    pub n_targets: usize,
    /// Number of herders.
    pub n_herders: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Distance walked per herder, m.
    pub path_length_m: Vec<f64>,
    /// Per herder: TA indices (0-based) in the order first engaged.
    pub selection_order: Vec<Vec<usize>>,
    /// Per herder: the selector's name.
    pub policies: Vec<String>,
    /// Ticks stepped.
    pub ticks: u64,
    /// Per herder: how often the progress watchdog handed its selector's decisions to SCA
    /// (`SelectionParams::watchdog_s`; 0 for heuristics and humans).
    pub fallbacks: Vec<u32>,
    /// Per herder: how often those hand-overs' SCA decisions changed the target in force
    /// ([`World::fallback_changes`]); a hand-over while SCA would chase the same TA changes
    /// nothing.
    pub fallback_changes: Vec<u32>,
}

/// One herder slot of a headless world: its selector and, where it walks unlike the
/// trial's AAs (the human-like herder's heading noise), its own navigation.
pub struct Slot {
    /// Its target selection.
    pub selector: Box<dyn TargetSelector>,
    /// Its navigation; `None`: the trial's ([`ModelParams::dpmp_for`]).
    pub dpmp: Option<DpmpParams>,
}

impl From<Box<dyn TargetSelector>> for Slot {
    fn from(selector: Box<dyn TargetSelector>) -> Self {
        Self { selector, dpmp: None }
    }
}

/// A world for `cond` with every herder slot an AA; `selectors[i]` drives slot `i`.
/// DPMP parameters by [`ModelParams::dpmp_for`]: the row's own columns where it carries
/// them, the profile's elsewhere, explicit overrides on top.
pub fn artificial_world(
    cond: &TrialCondition,
    selectors: Vec<Box<dyn TargetSelector>>,
    model: &ModelParams,
    time_limit_s: f64,
    seed: u64,
) -> World {
    world_of_slots(cond, selectors.into_iter().map(Slot::from).collect(), model, time_limit_s, seed)
}

/// [`artificial_world`] with a [`Slot`] per herder slot.
pub fn world_of_slots(cond: &TrialCondition, slots: Vec<Slot>, model: &ModelParams, time_limit_s: f64, seed: u64) -> World {
    assert_eq!(slots.len(), cond.herders.len(), "one selector per herder slot");
    let herders = cond
        .herders
        .iter()
        .zip(slots)
        .map(|(h, slot)| HerderSetup {
            pos: h.pos,
            heading: h.heading,
            controller: Controller::Artificial {
                dpmp: slot.dpmp.unwrap_or_else(|| model.dpmp_for(cond.dpmp.as_ref())),
                selection: model.selection.clone(),
                selector: slot.selector,
            },
        })
        .collect();
    World::new(TrialSetup { herders, targets: cond.targets.clone(), time_limit_s, seed }, model.world.clone())
}

/// The human-like herder ([`crate::humanlike`]) for slot `slot` of `cond`, in a run
/// seeded with `seed`: its selector (its rule drawn for this trial and slot) and its
/// navigation (the trial's, with its heading noise).
pub fn humanlike_slot(
    params: &HumanLikeParams,
    cond: &TrialCondition,
    slot: usize,
    model: &ModelParams,
    seed: u64,
) -> Result<Slot, String> {
    let sel = HumanLike::new(params, &model.selection, model.world.dt, selector_seed(seed, cond.trial_id, slot))?;
    Ok(Slot { selector: Box::new(sel), dpmp: Some(params.dpmp(&model.dpmp_for(cond.dpmp.as_ref()))) })
}

/// Runs `world` to its end, calling `on_tick` after every step (and once before the
/// first), and summarises it.
pub fn run_trial(trial_id: u32, mut world: World, mut on_tick: impl FnMut(&World)) -> TrialSummary {
    let n_h = world.herders().len();
    let n_t = world.targets().len();
    let mut order: Vec<Vec<usize>> = vec![Vec::new(); n_h];
    let mut fallbacks = vec![0u32; n_h];
    let mut record = |w: &mut World| {
        for e in w.drain_events() {
            match e.event {
                Event::EngagementStarted { herder, target } if !order[herder].contains(&target) => order[herder].push(target),
                Event::FallbackStarted { herder } => fallbacks[herder] += 1,
                _ => {}
            }
        }
    };
    record(&mut world);
    on_tick(&world);
    let outcome = loop {
        let out = world.step();
        record(&mut world);
        on_tick(&world);
        if let Some(o) = out {
            break o;
        }
    };
    TrialSummary {
        trial_id,
        n_targets: n_t,
        n_herders: n_h,
        outcome,
        duration_s: world.time(),
        path_length_m: world.path_lengths().to_vec(),
        selection_order: order,
        policies: (0..n_h).map(|h| world.selector_name(h).unwrap_or_else(|| "human".into())).collect(),
        ticks: world.tick(),
        fallbacks,
        fallback_changes: (0..n_h).map(|h| world.fallback_changes(h)).collect(),
    }
}
