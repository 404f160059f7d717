//! SE(2) poses. World frame: metres, x east, y north, θ counter-clockwise from +x.
//! A vehicle's own (ego) frame: origin at its centre, +x forward, +y to its left.

use nalgebra::{Isometry2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A pose in world metres and radians (or, where a doc says so, in another vehicle's frame).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    pub fn iso(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.theta)
    }

    pub fn from_iso(iso: &Isometry2<f64>) -> Self {
        Self::new(iso.translation.x, iso.translation.y, iso.rotation.angle())
    }

    /// `self ∘ local`: a pose given in this pose's frame, expressed in the parent frame.
    pub fn compose(&self, local: &Pose2) -> Pose2 {
        Self::from_iso(&(self.iso() * local.iso()))
    }

    pub fn inverse(&self) -> Pose2 {
        Self::from_iso(&self.iso().inverse())
    }

    /// This pose expressed in `frame`'s frame: `frame⁻¹ ∘ self`.
    pub fn relative_to(&self, frame: &Pose2) -> Pose2 {
        Self::from_iso(&(frame.iso().inverse() * self.iso()))
    }

    /// A point given in this pose's frame, in the parent frame.
    pub fn transform_point(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.iso() * Point2::new(x, y);
        (p.x, p.y)
    }

    /// A point given in the parent frame, in this pose's frame.
    pub fn inverse_transform_point(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.iso().inverse_transform_point(&Point2::new(x, y));
        (p.x, p.y)
    }

    pub fn distance(&self, other: &Pose2) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// Linear interpolation of position and shortest-arc interpolation of heading.
    pub fn lerp(&self, other: &Pose2, s: f64) -> Pose2 {
        let dtheta = wrap_angle(other.theta - self.theta);
        Pose2::new(
            self.x + s * (other.x - self.x),
            self.y + s * (other.y - self.y),
            wrap_angle(self.theta + s * dtheta),
        )
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let r = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r + std::f64::consts::TAU
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Pose2, b: &Pose2) -> bool {
        (a.x - b.x).abs() < 1e-9
            && (a.y - b.y).abs() < 1e-9
            && wrap_angle(a.theta - b.theta).abs() < 1e-9
    }

    #[test]
    fn relative_then_compose_round_trips() {
        let a = Pose2::new(3.0, -2.0, 0.7);
        let b = Pose2::new(-10.0, 4.5, -2.9);
        let rel = b.relative_to(&a);
        assert!(close(&a.compose(&rel), &b));
        assert!(close(&a.compose(&a.inverse()), &Pose2::default()));
    }

    #[test]
    fn points_round_trip_and_forward_is_plus_x() {
        let p = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let (wx, wy) = p.transform_point(1.0, 0.0);
        assert!(
            (wx - 1.0).abs() < 1e-12 && (wy - 3.0).abs() < 1e-12,
            "facing north, forward is +y"
        );
        let (lx, ly) = p.inverse_transform_point(wx, wy);
        assert!((lx - 1.0).abs() < 1e-12 && ly.abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for k in -20..20 {
            let a = wrap_angle(0.3 + k as f64 * 1.1);
            assert!(a > -std::f64::consts::PI && a <= std::f64::consts::PI);
        }
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
