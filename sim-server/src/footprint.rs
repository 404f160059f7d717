//! Oriented boxes: vehicle footprints and buildings. One type serves ground-truth checks,
//! lidar ray casting and collision scoring, so all three agree on what a footprint is.
//! A box's frame is whatever frame its pose was given in (world, or a vehicle's ego frame).

use mate_wire::Pose2;

/// An oriented rectangle: centre, unit axes (along = heading), half extents, bounding radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    pub cx: f64,
    pub cy: f64,
    /// cos and sin of the heading: the box's long axis is (cos, sin).
    pub cos: f64,
    pub sin: f64,
    /// Half length (along the heading) and half width, metres.
    pub hl: f64,
    pub hw: f64,
    /// Radius of the circle around the centre that holds the whole box.
    pub radius: f64,
}

impl Obb {
    /// The footprint of a `length` × `width` box centred on `pose`, heading along `pose.theta`.
    pub fn new(pose: &Pose2, length: f64, width: f64) -> Self {
        let (sin, cos) = pose.theta.sin_cos();
        let (hl, hw) = (length / 2.0, width / 2.0);
        Self {
            cx: pose.x,
            cy: pose.y,
            cos,
            sin,
            hl,
            hw,
            radius: hl.hypot(hw),
        }
    }

    /// The same box grown by `margin` metres on every side.
    pub fn inflated(&self, margin: f64) -> Self {
        let (hl, hw) = (self.hl + margin, self.hw + margin);
        Self {
            hl,
            hw,
            radius: hl.hypot(hw),
            ..*self
        }
    }

    /// The four corners, counter-clockwise from front-left.
    pub fn corners(&self) -> [(f64, f64); 4] {
        let (ux, uy) = (self.cos * self.hl, self.sin * self.hl);
        let (vx, vy) = (-self.sin * self.hw, self.cos * self.hw);
        [
            (self.cx + ux + vx, self.cy + uy + vy),
            (self.cx - ux + vx, self.cy - uy + vy),
            (self.cx - ux - vx, self.cy - uy - vy),
            (self.cx + ux - vx, self.cy + uy - vy),
        ]
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (dx, dy) = (x - self.cx, y - self.cy);
        (self.cos * dx + self.sin * dy).abs() <= self.hl
            && (-self.sin * dx + self.cos * dy).abs() <= self.hw
    }

    /// Whether the boxes share any point: bounding circles first (most pairs are far apart),
    /// then the separating-axis test on the four edge normals.
    #[inline]
    pub fn overlaps(&self, other: &Obb) -> bool {
        let (tx, ty) = (other.cx - self.cx, other.cy - self.cy);
        let r = self.radius + other.radius;
        if tx * tx + ty * ty > r * r {
            return false;
        }
        self.separating_axes_overlap(other, tx, ty)
    }

    fn separating_axes_overlap(&self, o: &Obb, tx: f64, ty: f64) -> bool {
        // Projections of one box's axes onto the other's: |u_a·u_b|, |u_a·v_b|, ...
        let c = self.cos * o.cos + self.sin * o.sin; // u_a·u_b = v_a·v_b
        let s = self.cos * o.sin - self.sin * o.cos; // u_a·v_b = −v_a·u_b
        let (ac, as_) = (c.abs(), s.abs());
        // Axes of self.
        let t = (tx * self.cos + ty * self.sin).abs();
        if t > self.hl + o.hl * ac + o.hw * as_ {
            return false;
        }
        let t = (-tx * self.sin + ty * self.cos).abs();
        if t > self.hw + o.hl * as_ + o.hw * ac {
            return false;
        }
        // Axes of other.
        let t = (tx * o.cos + ty * o.sin).abs();
        if t > o.hl + self.hl * ac + self.hw * as_ {
            return false;
        }
        let t = (-tx * o.sin + ty * o.cos).abs();
        t <= o.hw + self.hl * as_ + self.hw * ac
    }

    /// Distance along the unit ray (ox, oy) + t·(dx, dy), t ≥ 0, to the box's boundary
    /// (slab method in the box's own frame); 0 if the origin is inside, None if the ray misses.
    #[inline]
    pub fn ray_entry(&self, ox: f64, oy: f64, dx: f64, dy: f64) -> Option<f64> {
        let (rx, ry) = (ox - self.cx, oy - self.cy);
        let o = [
            self.cos * rx + self.sin * ry,
            -self.sin * rx + self.cos * ry,
        ];
        let d = [
            self.cos * dx + self.sin * dy,
            -self.sin * dx + self.cos * dy,
        ];
        let h = [self.hl, self.hw];
        let (mut t_min, mut t_max) = (f64::NEG_INFINITY, f64::INFINITY);
        for k in 0..2 {
            if d[k].abs() < 1e-12 {
                if o[k].abs() > h[k] {
                    return None;
                }
            } else {
                let inv = 1.0 / d[k];
                let (t1, t2) = ((-h[k] - o[k]) * inv, (h[k] - o[k]) * inv);
                t_min = t_min.max(t1.min(t2));
                t_max = t_max.min(t1.max(t2));
            }
        }
        (t_max >= t_min.max(0.0)).then_some(t_min.max(0.0))
    }

    /// Whether the segment from `a` to `b` shares any point with the box.
    pub fn meets_segment(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        if len < 1e-12 {
            return self.contains(a.0, a.1);
        }
        let (dx, dy) = ((b.0 - a.0) / len, (b.1 - a.1) / len);
        self.ray_entry(a.0, a.1, dx, dy).is_some_and(|t| t <= len)
    }

    /// This box expressed in `frame`'s frame (both given in the same parent frame).
    pub fn relative_to(&self, frame: &Pose2) -> Obb {
        let (x, y) = frame.inverse_transform_point(self.cx, self.cy);
        let (fs, fc) = frame.theta.sin_cos();
        // Heading difference via the angle-difference identities, no atan2 needed.
        let cos = self.cos * fc + self.sin * fs;
        let sin = self.sin * fc - self.cos * fs;
        Obb {
            cx: x,
            cy: y,
            cos,
            sin,
            ..*self
        }
    }

    /// The pose (centre and heading) of this box.
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.cx, self.cy, self.sin.atan2(self.cos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// Brute-force overlap: any corner of one inside the other, or edges crossing.
    fn brute_overlap(a: &Obb, b: &Obb) -> bool {
        let (ca, cb) = (a.corners(), b.corners());
        if ca.iter().any(|&(x, y)| b.contains(x, y)) || cb.iter().any(|&(x, y)| a.contains(x, y)) {
            return true;
        }
        let cross = |o: (f64, f64), p: (f64, f64), q: (f64, f64)| {
            (p.0 - o.0) * (q.1 - o.1) - (p.1 - o.1) * (q.0 - o.0)
        };
        for i in 0..4 {
            let (p1, p2) = (ca[i], ca[(i + 1) % 4]);
            for j in 0..4 {
                let (q1, q2) = (cb[j], cb[(j + 1) % 4]);
                let d1 = cross(q1, q2, p1);
                let d2 = cross(q1, q2, p2);
                let d3 = cross(p1, p2, q1);
                let d4 = cross(p1, p2, q2);
                if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                    return true;
                }
            }
        }
        false
    }

    #[test]
    fn separating_axes_agree_with_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut both = [0usize; 2];
        for _ in 0..20_000 {
            let mut random_box = || {
                let p = Pose2::new(
                    rng.random_range(-6.0..6.0),
                    rng.random_range(-6.0..6.0),
                    rng.random_range(-PI..PI),
                );
                Obb::new(&p, rng.random_range(0.5..8.0), rng.random_range(0.5..3.0))
            };
            let (a, b) = (random_box(), random_box());
            let fast = a.overlaps(&b);
            assert_eq!(fast, brute_overlap(&a, &b), "{a:?} {b:?}");
            both[fast as usize] += 1;
        }
        assert!(both[0] > 1000 && both[1] > 1000, "{both:?}");
    }

    #[test]
    fn touching_side_by_side_and_diagonal_gap() {
        let a = Obb::new(&Pose2::new(0.0, 0.0, 0.0), 4.5, 1.8);
        assert!(a.overlaps(&Obb::new(&Pose2::new(0.0, 1.79, 0.0), 4.5, 1.8)));
        assert!(!a.overlaps(&Obb::new(&Pose2::new(0.0, 1.81, 0.0), 4.5, 1.8)));
        // Rotated 45° near the corner: bounding circles overlap, the boxes do not.
        assert!(!a.overlaps(&Obb::new(&Pose2::new(3.6, 1.9, PI / 4.0), 1.0, 1.0)));
    }

    #[test]
    fn ray_entry_hits_the_near_face() {
        let b = Obb::new(&Pose2::new(10.0, 0.0, FRAC_PI_2), 4.0, 2.0);
        let t = b.ray_entry(0.0, 0.0, 1.0, 0.0).unwrap();
        assert!((t - 9.0).abs() < 1e-12);
        assert!(b.ray_entry(0.0, 0.0, -1.0, 0.0).is_none());
        assert!(b.ray_entry(0.0, 0.0, 0.0, 1.0).is_none());
        assert_eq!(b.ray_entry(10.0, 0.5, 1.0, 0.0), Some(0.0));
        // Grazing ray along the edge y = 2 still counts.
        assert!(b.ray_entry(0.0, 2.0, 1.0, 0.0).is_some());
    }

    #[test]
    fn relative_box_matches_relative_pose() {
        let frame = Pose2::new(3.0, -1.0, 0.8);
        let pose = Pose2::new(-4.0, 7.0, -2.1);
        let rel = Obb::new(&pose, 4.5, 1.8).relative_to(&frame);
        let expect = Obb::new(&pose.relative_to(&frame), 4.5, 1.8);
        for (p, q) in rel.corners().iter().zip(expect.corners()) {
            assert!((p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9);
        }
    }
}
