//! Every number of the model, in one place (SPEC §1–5). Defaults are the thesis' values
//! and rules (the [`Profile::Thesis`] profile); fields marked **[decision]** are choices
//! the thesis leaves open (see SPEC.md). [`Profile::Improved`] is the second named set of
//! rules (faster, fewer idle herders), which a study or a run may choose; every trial
//! records the profile it ran under.

use serde::{Deserialize, Serialize};

/// Ticks per second: the world's fixed step, the same for the server's rooms, headless
/// runs and the clients' input clocks (SPEC §1).
pub const TICK_HZ: u32 = 50;
/// The tick length, s: `1 / TICK_HZ` (0.02), the default [`WorldParams::dt`].
pub const TICK_S: f64 = 1.0 / TICK_HZ as f64;
/// The tick length, ms (20).
pub const TICK_MS: f64 = 1000.0 / TICK_HZ as f64;
/// The tick length, µs (20 000): the server's beat.
pub const TICK_US: u64 = 1_000_000 / TICK_HZ as u64;

/// The field, the target agents' dynamics (eq. 3.1) and the trial rules.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WorldParams {
    /// Fixed step, s: [`TICK_S`] (50 Hz) everywhere, server and headless runs (SPEC §1).
    pub dt: f64,
    /// Half of the field's 120 m width (x in [-60, 60]), m (ch. 3.1.1).
    pub half_width: f64,
    /// Half of the field's 90 m depth (y in [-45, 45]), m (ch. 3.1.1).
    pub half_depth: f64,
    /// Radius `R_C` of the containment zone centred at the origin, m.
    pub cz_radius: f64,
    /// Drag `beta` of eq. 3.1, s^-1.
    pub ta_drag: f64,
    /// Repulsion gain `alpha_r` of eq. 3.1, m^2 s^-2.
    pub ta_repulsion: f64,
    /// Influence radius `d_i`: herders further than this exert no repulsion, m.
    pub influence_radius: f64,
    /// Clamp on the magnitude of the summed repulsion, m s^-2 ("clamped at 30N", unit mass).
    pub repulsion_clamp: f64,
    /// Inward push on a TA touching a wall (centre within `ta_radius` of it), m s^-2.
    /// The centre is clamped at the wall line. **[decision on the exact form]**
    pub wall_push: f64,
    /// TA body radius, m; the wall contact distance. **[decision]**
    pub ta_radius: f64,
    /// Herder body radius: herders are clamped this far inside the walls, m. **[decision]**
    pub herder_radius: f64,
    /// A TA inside the CZ slower than this is contained, m/s (SPEC §2).
    pub contained_speed: f64,
    /// Speed of a human herder while any movement key is held, m/s (ch. 3.1.1).
    pub human_speed: f64,
    /// A herder within this distance of a TA is engaging it (events, selection order), m.
    pub engagement_radius: f64,
    /// Brownian noise on TA velocity, m s^-1.5 (0 = off, the thesis' model). Seeded.
    pub ta_noise: f64,
    /// Step of the TA rest-point prediction (stopping rule, settling), s. **[decision]**
    pub predict_dt: f64,
    /// Horizon of the TA rest-point prediction, s. **[decision]**
    pub predict_horizon: f64,
    /// A TA inside the CZ, not yet contained, whose predicted rest point lies this far
    /// inside the CZ edge is *settling*: it will come to rest in the CZ by itself, m. **[decision]**
    pub settle_margin: f64,
    /// `false` (the thesis, SPEC §2): a TA is contained while it is inside the CZ and
    /// slower than `contained_speed`, judged every tick, and a trial ends when all are
    /// contained at the same tick. `true`: once contained it stays so until it leaves the
    /// CZ (speeding up inside the CZ does not undo it). Either way, leaving the CZ after
    /// having been contained is an escape. **[decision]**
    pub containment_latches: bool,
}

impl Default for WorldParams {
    fn default() -> Self {
        Self {
            dt: TICK_S,
            half_width: 60.0,
            half_depth: 45.0,
            cz_radius: 4.0,
            ta_drag: 0.2,
            ta_repulsion: 20.0,
            influence_radius: 10.0,
            repulsion_clamp: 30.0,
            wall_push: 4.0,
            ta_radius: 0.5,
            herder_radius: 0.5,
            contained_speed: 0.1,
            human_speed: 5.0,
            engagement_radius: 10.0,
            ta_noise: 0.0,
            predict_dt: 0.1,
            predict_horizon: 30.0,
            settle_margin: 1.0,
            containment_latches: false,
        }
    }
}

/// The artificial herder's DPMP navigation model (eqs. 4.2–4.6, 5.1, 6.1; ch. 4.1.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DpmpParams {
    /// Heading damping `b`, s^-1.
    pub b: f64,
    /// Goal gain `k_g`.
    pub k_g: f64,
    /// Goal distance decay `c1`, m^-1.
    pub c1: f64,
    /// Goal distance floor `c2`.
    pub c2: f64,
    /// Gain of the target-as-repeller term `psi_T` (`k_o` in eq. 4.4, `k_targ` in the Unity files).
    pub k_t: f64,
    /// Angular decay of `psi_T`, `c3`.
    pub c3: f64,
    /// Distance decay of `psi_T`, `c4`, m^-1.
    pub c4: f64,
    /// Obstacle gain `k_o` (CZ centre, non-targeted TAs, other herders; eq. 6.2).
    pub k_o: f64,
    /// Angular decay of obstacle terms, `c5`.
    pub c5: f64,
    /// Distance decay of obstacle terms, `c6`, m^-1.
    pub c6: f64,
    /// Offset `c` of the goal point behind the target, m (eq. 4.3).
    pub offset: f64,
    /// `eps` of the `zeta` sigmoid, degrees (fig. 4.2).
    pub eps_deg: f64,
    /// Constant walking speed `v0`, m/s.
    pub v0: f64,
    /// The goal point is clamped to the field shrunk by this much, m. **[decision]**
    pub goal_wall_margin: f64,
    /// Stop while the target's predicted rest point lies this far inside the CZ edge, m
    /// (SPEC §4: "a margin of ~1 m inside R_C works"). **[decision]**
    pub stop_margin: f64,
    /// Gain of the CZ-centre repeller `psi_C` (eq. 4.6; `k_czone` in the Unity files).
    pub k_cz: f64,
    /// Angular decay of `psi_C` (`c5` of eq. 4.6; `c6` in the Unity files).
    pub c5_cz: f64,
    /// Distance decay of `psi_C`, m^-1 (`c6` of eq. 4.6; `c7` in the Unity files).
    pub c6_cz: f64,
    /// A TA the herder cannot get behind (in a corner, or against a wall with no room
    /// beside it) is left to the wall's push: the goal point stands off this far from the
    /// corner along its longer wall, m. More than `influence_radius` plus the ~10 m a freed
    /// TA coasts, so the herder does not press it back. **[decision]**
    pub wall_standoff: f64,
    /// Stall relief: once the trial has made no progress for this long, s (the progress
    /// watchdog's measure: no uncontained TA 0.5 m closer to the CZ's centre, none
    /// contained), and until the next TA is contained, an AA whose target lies within
    /// `offset` of the zone's edge does not take contained TAs as obstacles (eq. 6.2's
    /// "other TAs"); the CZ's own repeller (eq. 4.6) still keeps it off the zone. 0 turns
    /// it off. With four TAs contained near the centre their repellers add up to five
    /// times the CZ's, and a last TA resting just outside the zone (4.65 m from the
    /// centre) could not be reached: both herders orbited 15–29 m out until the time
    /// limit, SCA's navigation as much as a learned selector's (issue 30). While it
    /// holds, neither the other herders nor the uncontained TAs are obstacles, whatever
    /// the target: two herders that blocked each other at a wall (each chasing a TA on the
    /// other's side), and a lone herder held at a wall by two resting TAs between it and
    /// its target, faced the wall until the time limit (issue 30). Only stalled trials
    /// change. **[decision]**
    pub stall_relief_s: f64,
    /// Motor noise on the heading: white noise of this intensity added to the heading
    /// rate's equation (a Wiener increment `heading_noise * sqrt(dt) * N(0, 1)` per tick),
    /// rad s^-1.5. 0 (every AA) turns it off; the human-like herder (`humanlike`) walks
    /// with it. Seeded per herder slot from the trial's seed, so a trial stays
    /// reproducible. **[decision]**
    pub heading_noise: f64,
}

impl Default for DpmpParams {
    fn default() -> Self {
        Self {
            b: 3.5,
            k_g: 43.4,
            c1: 0.1,
            c2: 0.4,
            k_t: 176.4,
            c3: 1.25,
            c4: 0.05,
            k_o: 176.4,
            c5: 0.64,
            c6: 0.15,
            offset: 8.5,
            eps_deg: 5.0,
            v0: 5.0,
            goal_wall_margin: 1.0,
            stop_margin: 1.0,
            k_cz: 176.4,
            c5_cz: 0.64,
            c6_cz: 0.15,
            wall_standoff: 20.0,
            stall_relief_s: 40.0,
            heading_noise: 0.0,
        }
    }
}

/// Timing and thresholds of the online target-selection policies (ch. 6.1.1, table 6.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SelectionParams {
    /// Decisions are re-evaluated this often, s.
    pub decision_period: f64,
    /// After the current target is contained, wait this long before choosing again, s.
    pub pause_after_containment: f64,
    /// TAs within this angular distance of the selected one are collinear (20 deg in ch. 6,
    /// 18.9 deg in ch. 5), degrees.
    pub collinear_deg: f64,
    /// Table 6.1 step 3 drops a target "in the containment zone and stationary". With
    /// this on, a *settling* TA (see `WorldParams::settle_margin`) counts as stationary:
    /// the AA lets it coast to rest and moves on, and no policy picks it. Off = wait for
    /// `contained` (speed < 0.1 m/s), the thesis' rule, which leaves the AA idle ~10 s
    /// per TA. **[decision]**
    pub release_settling: bool,
    /// Step 2's collinear group: `false` (the thesis) counts every uncontained TA within
    /// `collinear_deg` of the selection; `true` only those not closer to another herder.
    /// **[decision]**
    pub collinear_own_only: bool,
    /// Two AAs chasing one TA: the one further from it chooses afresh at its next
    /// decision (table 6.1 keeps a target until it is contained, so both may chase it
    /// while other TAs wait). **[decision]**
    pub yield_shared_target: bool,
    /// The progress watchdog: a learned or planning selector ([`TargetSelector::guarded`])
    /// gives way to SCA while no uncontained TA has come 0.5 m closer to the CZ's centre
    /// (or been contained), and the AA itself has not come 1 m closer to the TA it chases
    /// (a walk to a far TA), for this long, s; it takes over again at the field's next
    /// progress (`Event::FallbackStarted` / `FallbackEnded`). 0 turns it off.
    /// **[decision]**: a participant never watches an AA circle a resting TA for minutes.
    ///
    /// [`TargetSelector::guarded`]: crate::TargetSelector::guarded
    pub watchdog_s: f64,
}

impl Default for SelectionParams {
    fn default() -> Self {
        Self {
            decision_period: 0.25,
            pause_after_containment: 1.0,
            collinear_deg: 20.0,
            release_settling: false,
            collinear_own_only: false,
            yield_shared_target: false,
            watchdog_s: 20.0,
        }
    }
}

/// Reward of the learned target-selection policies, per decision step (SPEC §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RewardParams {
    /// Every decision step (0.25 s), whatever happened.
    pub step: f64,
    /// When a TA becomes contained, divided by the number of TAs.
    pub contained: f64,
    /// When a contained TA escapes, divided by the number of TAs.
    pub escaped: f64,
}

impl Default for RewardParams {
    fn default() -> Self {
        Self { step: -0.0001, contained: 0.6, escaped: -1.2 }
    }
}

/// A named set of the model's rules. Recorded with every trial (`simulate` output, the
/// server's trial rows, model cards).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Every rule as the thesis states it (SPEC §2, §4, table 6.1): the default for
    /// `simulate`, analysis and replication.
    #[default]
    Thesis,
    /// The thesis' model with the project's improvements: a *settling* TA releases its
    /// herder and is not picked (`release_settling`), containment latches until the TA
    /// leaves the CZ, the herder stops 1.5 m inside the CZ edge, the collinear rule
    /// groups only the herder's own TAs, and of two AAs chasing one TA the further one
    /// chooses another.
    /// The shipped learned models were trained under it.
    Improved,
}

impl Profile {
    /// Both, thesis first.
    pub const ALL: [Profile; 2] = [Profile::Thesis, Profile::Improved];

    /// The lowercase name used in files, flags and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Profile::Thesis => "thesis",
            Profile::Improved => "improved",
        }
    }

    /// The profile's parameters, no overrides.
    pub fn params(self) -> ModelParams {
        let mut m = ModelParams {
            profile: self,
            world: WorldParams::default(),
            dpmp: DpmpParams::default(),
            selection: SelectionParams::default(),
            overrides: Vec::new(),
        };
        if self == Profile::Improved {
            m.world.containment_latches = true;
            m.dpmp.stop_margin = 1.5;
            m.selection.release_settling = true;
            m.selection.collinear_own_only = true;
            m.selection.yield_shared_target = true;
        }
        m
    }
}

impl std::fmt::Display for Profile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Profile {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Profile::ALL
            .into_iter()
            .find(|p| p.as_str().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| ParamError(format!("unknown profile `{s}`: expected thesis or improved")))
    }
}

/// A parameter name or value that does not fit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ParamError(pub String);

/// Everything a world and its AAs run with: a profile, its parameters, and the explicit
/// overrides on top of them.
///
/// Precedence, lowest first: the profile's values; a condition row's own DPMP columns
/// (the Unity files that carry them); explicit overrides (`corral simulate --set`, a
/// study's `[parameters]`). An override is never silently lost to a file column.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelParams {
    /// The named rule set these values started from.
    pub profile: Profile,
    /// Field, TA dynamics, trial rules.
    pub world: WorldParams,
    /// Navigation (rows without DPMP columns).
    pub dpmp: DpmpParams,
    /// Decision timing and policy thresholds.
    pub selection: SelectionParams,
    /// Explicit overrides `group.name = value`, in the order given.
    #[serde(default)]
    pub overrides: Vec<(String, serde_json::Value)>,
}

impl Default for ModelParams {
    fn default() -> Self {
        Profile::Thesis.params()
    }
}

/// `params` with field `name` set to `value` through its serde form; the value must
/// have the field's type (number or boolean).
fn set_field<T: Serialize + serde::de::DeserializeOwned>(
    params: &T,
    group: &str,
    name: &str,
    value: &serde_json::Value,
) -> Result<T, ParamError> {
    let mut v = serde_json::to_value(params).map_err(|e| ParamError(e.to_string()))?;
    let obj = v.as_object_mut().ok_or_else(|| ParamError("parameters are not an object".into()))?;
    let Some(old) = obj.get(name) else {
        let known: Vec<&str> = obj.keys().map(String::as_str).collect();
        return Err(ParamError(format!("unknown parameter `{name}` in `{group}`; known: {}", known.join(", "))));
    };
    let ok = match old {
        serde_json::Value::Bool(_) => value.is_boolean(),
        serde_json::Value::Number(_) => value.as_f64().is_some_and(f64::is_finite),
        _ => false,
    };
    if !ok {
        let want = if old.is_boolean() { "true or false" } else { "a finite number" };
        return Err(ParamError(format!("`{value}` for `{group}.{name}` is not {want}")));
    }
    obj.insert(name.to_string(), value.clone());
    serde_json::from_value(v).map_err(|e| ParamError(format!("`{group}.{name}`: {e}")))
}

impl ModelParams {
    /// Parses a value as given on a command line (`1.5`, `true`, `off`) for `key`.
    pub fn parse_value(key: &str, value: &str) -> Result<serde_json::Value, ParamError> {
        match value.trim() {
            "true" | "on" => Ok(serde_json::Value::Bool(true)),
            "false" | "off" => Ok(serde_json::Value::Bool(false)),
            v => v
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .map(|x| serde_json::json!(x))
                .ok_or_else(|| ParamError(format!("`{value}` for `{key}` is not a number or true/false"))),
        }
    }

    /// Applies and records the override `key = value` (`dpmp.k_g`, `world.ta_drag`,
    /// `selection.release_settling`); a wrong name or type is an error and changes nothing.
    pub fn set(&mut self, key: &str, value: serde_json::Value) -> Result<(), ParamError> {
        let (group, name) =
            key.split_once('.').ok_or_else(|| ParamError(format!("`{key}`: expected GROUP.NAME (world, dpmp or selection)")))?;
        match group {
            "world" => self.world = set_field(&self.world, group, name, &value)?,
            "dpmp" => self.dpmp = set_field(&self.dpmp, group, name, &value)?,
            "selection" => self.selection = set_field(&self.selection, group, name, &value)?,
            _ => {
                return Err(ParamError(format!("`{key}`: the group must be world, dpmp or selection")));
            }
        }
        self.overrides.retain(|(k, _)| k != key);
        self.overrides.push((key.to_string(), value));
        Ok(())
    }

    /// `set` from text (`dpmp.k_g=10` split by the caller).
    pub fn set_str(&mut self, key: &str, value: &str) -> Result<(), ParamError> {
        let v = Self::parse_value(key, value)?;
        self.set(key, v)
    }

    /// The DPMP parameters for a condition row: the row's own columns when it has them
    /// (else the profile's), then every `dpmp.*` override on top.
    pub fn dpmp_for(&self, row: Option<&DpmpParams>) -> DpmpParams {
        let Some(row) = row else {
            return self.dpmp.clone();
        };
        // The columns the Unity files carry come from the row; every other rule (stop
        // margin, wall stand-off, ...) follows the profile.
        let mut d = DpmpParams {
            offset: row.offset,
            b: row.b,
            k_g: row.k_g,
            c1: row.c1,
            c2: row.c2,
            k_t: row.k_t,
            c3: row.c3,
            c4: row.c4,
            k_o: row.k_o,
            c5: row.c5,
            c6: row.c6,
            k_cz: row.k_cz,
            c5_cz: row.c5_cz,
            c6_cz: row.c6_cz,
            ..self.dpmp.clone()
        };
        for (key, value) in &self.overrides {
            if let Some(name) = key.strip_prefix("dpmp.")
                && let Ok(next) = set_field(&d, "dpmp", name, value)
            {
                d = next;
            }
        }
        d
    }
}
