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
/// origin), in [0, pi]: the thesis' "angular distance".
#[inline]
pub fn angular_distance(a: DVec2, b: DVec2) -> f64 {
    wrap(bearing(a) - bearing(b)).abs()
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
    fn angular_distance_is_symmetric_and_wraps() {
        let a = DVec2::new(-1.0, -10.0); // just left of -y
        let b = DVec2::new(1.0, -10.0); // just right of -y
        let d = angular_distance(a, b);
        assert!((d - 2.0 * (0.1f64).atan()).abs() < 1e-12);
        assert_eq!(d, angular_distance(b, a));
    }
}
