//! Angles in the thesis' (Unity) convention: measured from +y, clockwise positive.

use glam::DVec2;
use std::f64::consts::{PI, TAU};

/// Wraps an angle to (-pi, pi].
#[inline]
pub fn wrap(a: f64) -> f64 {
    let mut r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI {
        r += TAU;
    }
    r
}

/// Bearing of a vector: `atan2(d.x, d.y)` (0 = +y, clockwise positive).
#[inline]
pub fn bearing(d: DVec2) -> f64 {
    d.x.atan2(d.y)
}

/// Unit direction of heading `a`: `(sin a, cos a)`.
#[inline]
pub fn direction(a: f64) -> DVec2 {
    let (s, c) = a.sin_cos();
    DVec2::new(s, c)
}

/// Angle between the position vectors of `a` and `b` seen from the CZ centre (the
/// origin), in [0, pi]: the thesis' "angular distance". One `atan2`, no wrapping.
#[inline]
pub fn angular_distance(a: DVec2, b: DVec2) -> f64 {
    a.perp_dot(b).abs().atan2(a.dot(b))
}

/// `wrap(phi - bearing(d))` for the heading direction `h = direction(phi)`: the heading's
/// angle from `d`, clockwise positive, in (-pi, pi]. One `atan2`, no wrapping.
#[inline]
pub fn heading_offset(h: DVec2, d: DVec2) -> f64 {
    // sin(phi - theta) |d| = h.x d.y - h.y d.x ; cos(phi - theta) |d| = h . d
    (h.x * d.y - h.y * d.x).atan2(h.dot(d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_lands_in_half_open_interval() {
        assert_eq!(wrap(PI), PI);
        assert_eq!(wrap(-PI), PI);
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap(-7.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn bearing_is_clockwise_from_plus_y() {
        assert_eq!(bearing(DVec2::new(0.0, 1.0)), 0.0);
        assert!((bearing(DVec2::new(1.0, 0.0)) - PI / 2.0).abs() < 1e-12);
        let d = direction(PI / 2.0);
        assert!((d - DVec2::X).length() < 1e-12);
    }

    #[test]
    fn heading_offset_matches_wrapped_bearing_difference() {
        for i in 0..72 {
            let phi = wrap(i as f64 * 0.37 - 9.0);
            for j in 0..36 {
                let d = direction(j as f64 * 0.61) * (1.0 + j as f64);
                let expected = wrap(phi - bearing(d));
                let got = heading_offset(direction(phi), d);
                assert!((wrap(got - expected)).abs() < 1e-9, "phi {phi} d {d:?}: {got} vs {expected}");
            }
        }
        let a = DVec2::new(3.0, 1.0);
        let b = DVec2::new(-2.0, 5.0);
        assert!((angular_distance(a, b) - wrap(bearing(a) - bearing(b)).abs()).abs() < 1e-12);
    }

    #[test]
    fn angular_distance_is_symmetric_and_wraps() {
        let a = DVec2::new(-1.0, -10.0); // just left of -y
        let b = DVec2::new(1.0, -10.0); // just right of -y
        let d = angular_distance(a, b);
        assert!((d - 2.0 * (0.1f64).atan()).abs() < 1e-12);
        assert_eq!(d, angular_distance(b, a));
    }
}
