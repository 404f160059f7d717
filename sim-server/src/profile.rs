//! Randomised straight-line speed profiles (paper, "Communication-Critical Simulator"): a
//! vehicle waits until `depart`, then its speed varies linearly between knots drawn from the
//! group's speed range, until it has covered the `length` of its segment and parks.

/// Arc length along the segment as a function of time. Speeds are m/s, times seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    /// Departure time; may be negative (the vehicle entered the episode already driving).
    pub depart: f64,
    /// Seconds between knots; ignored with a single knot (constant speed).
    pub interval: f64,
    /// Speed at knot j (time depart + j·interval); the last one holds afterwards.
    pub speeds: Vec<f64>,
    /// Segment length, metres.
    pub length: f64,
    /// Distance covered at each knot.
    cumulative: Vec<f64>,
}

impl SpeedProfile {
    /// `speeds` must be positive and non-empty.
    pub fn new(depart: f64, interval: f64, speeds: Vec<f64>, length: f64) -> Self {
        let mut cumulative = Vec::with_capacity(speeds.len());
        let mut d = 0.0;
        for (j, &v) in speeds.iter().enumerate() {
            cumulative.push(d);
            if let Some(&next) = speeds.get(j + 1) {
                d += 0.5 * (v + next) * interval;
            }
        }
        Self {
            depart,
            interval,
            speeds,
            length,
            cumulative,
        }
    }

    /// Distance from the start at time `t`, in [0, length].
    pub fn distance(&self, t: f64) -> f64 {
        let tau = t - self.depart;
        if tau <= 0.0 {
            return 0.0;
        }
        let last = self.speeds.len() - 1;
        let j = if last == 0 {
            0
        } else {
            ((tau / self.interval) as usize).min(last)
        };
        // With one knot the interval may be infinite: never multiply it by zero.
        let dt = if j == 0 {
            tau
        } else {
            tau - j as f64 * self.interval
        };
        let v = self.speeds[j];
        let d = if j == last {
            self.cumulative[j] + v * dt
        } else {
            let a = (self.speeds[j + 1] - v) / self.interval;
            self.cumulative[j] + v * dt + 0.5 * a * dt * dt
        };
        d.min(self.length)
    }

    /// Time at which the vehicle has covered `d` metres (clamped to [0, length]).
    pub fn time_at(&self, d: f64) -> f64 {
        let d = d.clamp(0.0, self.length);
        let last = self.speeds.len() - 1;
        let j = self
            .cumulative
            .partition_point(|&c| c <= d)
            .saturating_sub(1)
            .min(last);
        let rem = d - self.cumulative[j];
        let v = self.speeds[j];
        let tau = if j == last {
            rem / v
        } else {
            let a = (self.speeds[j + 1] - v) / self.interval;
            if a.abs() < 1e-12 {
                rem / v
            } else {
                (-v + (v * v + 2.0 * a * rem).max(0.0).sqrt()) / a
            }
        };
        let knot = if j == 0 {
            0.0
        } else {
            j as f64 * self.interval
        };
        self.depart + knot + tau
    }

    /// When the vehicle reaches the end of its segment.
    pub fn arrival(&self) -> f64 {
        self.time_at(self.length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_and_time_are_inverse() {
        let p = SpeedProfile::new(1.5, 2.0, vec![6.0, 14.0, 8.0, 10.0], 80.0);
        assert_eq!(p.distance(1.0), 0.0);
        let mut prev = 0.0;
        for k in 0..200 {
            let t = 1.5 + k as f64 * 0.05;
            let d = p.distance(t);
            assert!(d >= prev - 1e-12, "monotone");
            prev = d;
            if d < p.length - 1e-9 {
                assert!(
                    (p.time_at(d) - t).abs() < 1e-9,
                    "t {t} d {d} back {}",
                    p.time_at(d)
                );
            }
        }
        // First segment accelerates 6 → 14 m/s over 2 s: 20 m.
        assert!((p.distance(3.5) - 20.0).abs() < 1e-12);
        assert!((p.distance(p.arrival()) - 80.0).abs() < 1e-9);
    }

    #[test]
    fn constant_speed_and_negative_departure() {
        let p = SpeedProfile::new(-2.0, f64::INFINITY, vec![10.0], 50.0);
        assert!((p.distance(0.0) - 20.0).abs() < 1e-12);
        assert!((p.arrival() - 3.0).abs() < 1e-12);
        assert_eq!(p.distance(10.0), 50.0);
    }
}
