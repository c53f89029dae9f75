//! Every number of the model, in one place (SPEC §1–5). Defaults are the thesis' values;
//! fields marked **[decision]** are choices the thesis leaves open (see SPEC.md).

use serde::{Deserialize, Serialize};

/// The field, the target agents' dynamics (eq. 3.1) and the trial rules.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WorldParams {
    /// Fixed step, s. 50 Hz everywhere: server and headless runs (SPEC §1).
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
}

impl Default for WorldParams {
    fn default() -> Self {
        Self {
            dt: 0.02,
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
    /// Stop while the target's predicted rest point lies this far inside the CZ edge, m. **[decision]**
    pub stop_margin: f64,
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
            stop_margin: 1.5,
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
    /// `contained` (speed < 0.1 m/s), which leaves the AA idle ~10 s per TA. **[decision]**
    pub release_settling: bool,
}

impl Default for SelectionParams {
    fn default() -> Self {
        Self { decision_period: 0.25, pause_after_containment: 1.0, collinear_deg: 20.0, release_settling: true }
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
