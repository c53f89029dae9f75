//! The DPMP heading dynamics of the artificial herder (eq. 6.1) and its stopping rule.
//!
//! `phi'' = -b phi' + psi_G + psi_T + sum_i psi_O_i`, integrated semi-implicitly with the
//! world's `dt`; the herder walks at `v0` along `phi` unless the stopping rule holds.

use crate::geom::{angular_distance, direction, heading_offset};
use crate::params::{DpmpParams, WorldParams};
use glam::DVec2;

/// The terms of eq. 6.1 at one instant, kept apart so tests can check each sign.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HeadingTerms {
    /// `-b phi'`.
    pub damping: f64,
    /// `psi_G`: attraction to the goal point behind the target.
    pub goal: f64,
    /// `psi_T`: the target as a repeller, faded by `zeta`.
    pub target: f64,
    /// `sum psi_O`: CZ centre, non-targeted TAs, other herders.
    pub obstacles: f64,
}

impl HeadingTerms {
    /// `phi''`.
    pub fn sum(&self) -> f64 {
        self.damping + self.goal + self.target + self.obstacles
    }
}

/// The goal point `x_c = x + c x/|x|`, clamped to the field shrunk by `goal_wall_margin`.
///
/// **[decision]** A TA touching a wall cannot be got behind: a goal clamped between it
/// and the CZ would press it into the wall (in a corner, for good). So for a TA touching
/// a wall the goal lies `c` beside it *along* the wall, on the side away from the CZ
/// (the other side when that is blocked): the herder then pushes it along the wall
/// with less than the wall's push, which sets it free into the field.
pub fn goal_point(target: DVec2, p: &DpmpParams, w: &WorldParams) -> DVec2 {
    let hx = w.half_width - p.goal_wall_margin;
    let hy = w.half_depth - p.goal_wall_margin;
    let clamp = |g: DVec2| DVec2::new(g.x.clamp(-hx, hx), g.y.clamp(-hy, hy));
    let touch_x = target.x.abs() >= w.half_width - w.ta_radius;
    let touch_y = target.y.abs() >= w.half_depth - w.ta_radius;
    if touch_x || touch_y {
        // Along the wall touched (the x wall when in a corner).
        let along = if touch_x { DVec2::Y } else { DVec2::X };
        let s = if along.dot(target) >= 0.0 { 1.0 } else { -1.0 };
        let away = clamp(target + along * (s * p.offset));
        if (away - target).length() >= p.offset * 0.5 {
            return away;
        }
        return clamp(target - along * (s * p.offset));
    }
    let r = target.length();
    let raw = if r > 1e-9 { target + target * (p.offset / r) } else { target };
    clamp(raw)
}

/// `zeta = 1 - sigmoid(eps - angle(x, y))`, the angle in degrees (fig. 4.2).
#[inline]
pub fn zeta(target: DVec2, herder: DVec2, p: &DpmpParams) -> f64 {
    let ang = angular_distance(target, herder).to_degrees();
    1.0 - 1.0 / (1.0 + (-(p.eps_deg - ang)).exp())
}

/// One repeller term `k (phi - theta) exp(-ca |phi - theta|) exp(-cd d)`; `h` is the
/// heading's direction.
#[inline]
fn repeller(h: DVec2, from: DVec2, at: DVec2, k: f64, ca: f64, cd: f64) -> f64 {
    let d = at - from;
    let diff = heading_offset(h, d);
    k * diff * (-ca * diff.abs() - cd * d.length()).exp()
}

/// The terms of eq. 6.1 for a herder at `pos` with heading `phi` and rate `phi_rate`,
/// chasing the TA at `target`, avoiding every point in `obstacles` and the CZ centre.
pub fn heading_terms(
    pos: DVec2,
    phi: f64,
    phi_rate: f64,
    target: DVec2,
    obstacles: impl Iterator<Item = DVec2>,
    p: &DpmpParams,
    w: &WorldParams,
) -> HeadingTerms {
    let h = direction(phi);
    let goal = goal_point(target, p, w);
    let to_goal = goal - pos;
    let goal_term = -p.k_g * heading_offset(h, to_goal) * ((-p.c1 * to_goal.length()).exp() + p.c2);
    let target_term = zeta(target, pos, p) * repeller(h, pos, target, p.k_t, p.c3, p.c4);
    let mut obstacle_term = repeller(h, pos, DVec2::ZERO, p.k_o, p.c5, p.c6);
    for o in obstacles {
        obstacle_term += repeller(h, pos, o, p.k_o, p.c5, p.c6);
    }
    HeadingTerms { damping: -p.b * phi_rate, goal: goal_term, target: target_term, obstacles: obstacle_term }
}

/// Repulsion on a TA at `ta` from herders at `herders` (eq. 3.1, summed, clamped).
#[inline]
pub fn repulsion(ta: DVec2, herders: impl Iterator<Item = DVec2>, w: &WorldParams) -> DVec2 {
    let r2max = w.influence_radius * w.influence_radius;
    let mut acc = DVec2::ZERO;
    for h in herders {
        let d = ta - h;
        let d2 = d.length_squared();
        if d2 < r2max && d2 > 1e-12 {
            acc += d * (w.ta_repulsion / d2);
        }
    }
    let m = acc.length();
    if m > w.repulsion_clamp { acc * (w.repulsion_clamp / m) } else { acc }
}

/// Where a TA at `pos` with velocity `vel` comes to rest if every herder stays where it
/// is: rolled forward with `WorldParams::predict_dt` while a herder is within reach, then the closed
/// form of pure drag (`x + v / beta`). Walls are ignored (the CZ is far from them).
pub fn predicted_rest_point(
    mut pos: DVec2,
    mut vel: DVec2,
    herders: &[DVec2],
    w: &WorldParams,
) -> DVec2 {
    let h = w.predict_dt;
    let steps = (w.predict_horizon / h).ceil() as usize;
    let r2max = w.influence_radius * w.influence_radius;
    for _ in 0..steps {
        if herders.iter().all(|&y| (pos - y).length_squared() >= r2max) {
            return pos + vel / w.ta_drag;
        }
        let a = repulsion(pos, herders.iter().copied(), w) - w.ta_drag * vel;
        vel += a * h;
        pos += vel * h;
    }
    pos
}
