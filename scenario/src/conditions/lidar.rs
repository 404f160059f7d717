//! Degraded lidar: a shorter range, fewer beams, beams that return nothing (dropout) and
//! returns from nothing (spurious: rain, dust, multipath), for every vehicle or for some
//! groups. [`LidarConditions::beam`] decides one beam of one scan from a hash of the episode's
//! seed, the frame, the vehicle and the beam, so every run sees the same scans.

use super::draw::{self, Domain};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConditions {
    /// Range limit, metres, below the sensor's own (`sensors.lidar.range`); absent, the
    /// sensor's.
    pub range_m: Option<f64>,
    /// Beams kept, evenly spaced, of the sensor's `sensors.lidar.beams`; absent, all.
    pub beams: Option<usize>,
    /// Probability that a beam returns nothing in a scan.
    pub dropout: f64,
    /// Probability that a beam returns from nothing, at a range uniform within the limit.
    pub spurious: f64,
    /// The groups whose vehicles have this lidar; empty, every vehicle.
    pub groups: Vec<String>,
}

/// What becomes of one beam of one scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Beam {
    /// It measures as the sensor does, up to this range limit, metres.
    Measures { range_m: f64 },
    /// It returns nothing.
    Silent,
    /// It returns from nothing at this range, metres, unless something real is nearer.
    Spurious { range_m: f64 },
}

impl LidarConditions {
    /// The sensor as it is built: nothing degraded.
    pub fn is_ideal(&self) -> bool {
        self.range_m.is_none()
            && self.beams.is_none()
            && self.dropout == 0.0
            && self.spurious == 0.0
    }

    /// The same conditions with a range or beam count that the sensor (`range_m`, `beams`)
    /// already has written as absent, so that equal sensors compare (and key caches) equal.
    pub fn normalised(mut self, range_m: f64, beams: usize) -> Self {
        if self.range_m.is_some_and(|r| r >= range_m) {
            self.range_m = None;
        }
        if self.beams.is_some_and(|b| b >= beams) {
            self.beams = None;
        }
        self
    }

    /// Whether a vehicle of `group` has the degraded lidar.
    pub fn applies_to(&self, group: &str) -> bool {
        !self.is_ideal() && (self.groups.is_empty() || self.groups.iter().any(|g| g == group))
    }

    /// Beam `beam` of the `beams` of a sensor with range `range_m`, in the scan of `vehicle`
    /// at `frame` of the episode of `seed`.
    pub fn beam(
        &self,
        (seed, frame, vehicle): (u64, u32, u32),
        beam: usize,
        beams: usize,
        range_m: f64,
    ) -> Beam {
        let limit = self.range_m.map_or(range_m, |r| r.min(range_m));
        // `kept` evenly spaced beams of `beams`: beam i is kept when i·kept mod beams < kept.
        if let Some(kept) = self.beams
            && (beam * kept) % beams >= kept
        {
            return Beam::Silent;
        }
        let fields = [seed, frame as u64, vehicle as u64, beam as u64];
        let draw = |i: u64| draw::uniform(Domain::Lidar, &fields, i);
        if self.dropout > 0.0 && draw(0) < self.dropout {
            return Beam::Silent;
        }
        if self.spurious > 0.0 && draw(1) < self.spurious {
            return Beam::Spurious {
                range_m: draw(2) * limit,
            };
        }
        Beam::Measures { range_m: limit }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(l: &LidarConditions, f: impl Fn(Beam) -> bool) -> usize {
        (0..360 * 20)
            .filter(|&i| f(l.beam((1, (i / 360) as u32, 3), i % 360, 360, 20.0)))
            .count()
    }

    #[test]
    fn an_ideal_lidar_measures_every_beam_to_its_range() {
        let l = LidarConditions::default();
        assert!(l.is_ideal() && !l.applies_to("cars"));
        assert_eq!(count(&l, |b| b == Beam::Measures { range_m: 20.0 }), 7200);
    }

    #[test]
    fn fewer_beams_keep_an_even_spread_and_a_shorter_range_caps_the_rest() {
        let l = LidarConditions {
            beams: Some(90),
            range_m: Some(15.0),
            ..Default::default()
        };
        let kept: Vec<usize> = (0..360)
            .filter(|&i| l.beam((0, 0, 0), i, 360, 20.0) == Beam::Measures { range_m: 15.0 })
            .collect();
        assert_eq!(kept.len(), 90);
        assert!(kept.windows(2).all(|w| w[1] - w[0] == 4), "{kept:?}");
        // A longer limit than the sensor's is the sensor's.
        let far = LidarConditions {
            range_m: Some(50.0),
            ..Default::default()
        };
        assert_eq!(
            far.beam((0, 0, 0), 0, 360, 20.0),
            Beam::Measures { range_m: 20.0 }
        );
    }

    #[test]
    fn dropout_and_spurious_returns_have_their_rates_and_only_the_named_groups_suffer() {
        let l = LidarConditions {
            dropout: 0.3,
            spurious: 0.1,
            groups: vec!["trucks".into()],
            ..Default::default()
        };
        assert!(l.applies_to("trucks") && !l.applies_to("cars"));
        let silent = count(&l, |b| b == Beam::Silent) as f64 / 7200.0;
        assert!((silent - 0.3).abs() < 0.03, "{silent}");
        // Of the beams that do not drop out, 10 % return from nothing.
        let spurious = count(&l, |b| matches!(b, Beam::Spurious { .. })) as f64 / 7200.0;
        assert!((spurious - 0.07).abs() < 0.015, "{spurious}");
        assert_eq!(
            l.beam((1, 2, 3), 7, 360, 20.0),
            l.beam((1, 2, 3), 7, 360, 20.0)
        );
    }
}
