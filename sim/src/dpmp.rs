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

/// The goal point `x_c = x + c x/|x|`, clamped into the field.
///
/// **[decision]** Away from the walls the goal is clamped to the field shrunk by
/// `goal_wall_margin` (a goal outside would pin the herder against the wall). Near a wall
/// a herder can only push a TA along it or off it if it gets as far out as the wall lets
/// it, so on an axis where the TA is within `goal_wall_margin + ta_radius` of a wall the
/// goal may go out to the herder's own clamp line (`herder_radius`): never on the field
/// side of the TA, which would press it into the wall.
///
/// A TA touching a wall cannot be got behind. Against one wall the goal lies `c` beside
/// it *along* the wall on the side away from the CZ, so the herder pushes it along the
/// wall while the wall's push sets it free into the field. In a corner, or against a wall
/// with no room on the far side, no herder position pushes it anywhere but into a wall:
/// the goal then stands off `wall_standoff` from the corner along its longer wall, out of
/// the TA's way, and the wall's push frees the TA (the earlier fallback, `c` on the CZ
/// side, pressed the TA into the corner for good).
pub fn goal_point(target: DVec2, p: &DpmpParams, w: &WorldParams) -> DVec2 {
    let near = p.goal_wall_margin + w.ta_radius;
    let margin = |half: f64, v: f64| {
        if half - v.abs() <= near { w.herder_radius } else { p.goal_wall_margin }
    };
    let hx = w.half_width - margin(w.half_width, target.x);
    let hy = w.half_depth - margin(w.half_depth, target.y);
    let clamp = |g: DVec2| DVec2::new(g.x.clamp(-hx, hx), g.y.clamp(-hy, hy));
    let touch_x = target.x.abs() >= w.half_width - w.ta_radius;
    let touch_y = target.y.abs() >= w.half_depth - w.ta_radius;
    // The stand-off for a TA at the corner nearest it: on the longer wall, towards the
    // CZ, on the herder's clamp line. One point per corner whether the TA touches one wall
    // or both, so the herder does not hover between two (and pin the TA meanwhile); on
    // the longer wall, so the TA's way out of the corner (diagonal, or straight off the
    // other wall) does not run into the herder.
    let standoff = || {
        let corner = DVec2::new(w.half_width.copysign(target.x), w.half_depth.copysign(target.y));
        let along = if w.half_width >= w.half_depth { DVec2::X } else { DVec2::Y };
        let s = if along.dot(corner) >= 0.0 { -1.0 } else { 1.0 };
        let inset = DVec2::new(w.herder_radius.copysign(-corner.x), w.herder_radius.copysign(-corner.y));
        corner + inset + along * (s * p.wall_standoff)
    };
    match (touch_x, touch_y) {
        (true, true) => standoff(),
        (true, false) | (false, true) => {
            let along = if touch_x { DVec2::Y } else { DVec2::X };
            let s = if along.dot(target) >= 0.0 { 1.0 } else { -1.0 };
            let away = clamp(target + along * (s * p.offset));
            if (away - target).dot(along * s) >= p.offset * 0.5 {
                return away;
            }
            standoff()
        }
        (false, false) => {
            let r = target.length();
            let raw = if r > 1e-9 { target + target * (p.offset / r) } else { target };
            clamp(raw)
        }
    }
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
    // The CZ centre (eq. 4.6, its own coupling), then every other TA and herder (eq. 6.2).
    let mut obstacle_term = repeller(h, pos, DVec2::ZERO, p.k_cz, p.c5_cz, p.c6_cz);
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
pub fn predicted_rest_point(mut pos: DVec2, mut vel: DVec2, herders: &[DVec2], w: &WorldParams) -> DVec2 {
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
