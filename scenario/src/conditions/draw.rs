//! Seeded draws for the conditions: SplitMix64 over a domain constant and the fields that
//! name the draw (seed, frame, vehicles, beam), so that no run's order of events changes one.

/// What a draw is for; each kind starts from its own constant, so two kinds never share draws.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Domain {
    Link,
    PoseBias,
    PoseNoise,
    Lidar,
}

impl Domain {
    fn constant(self) -> u64 {
        match self {
            Domain::Link => 0x6d61_7465_6c69_6e6b,      // "matelink"
            Domain::PoseBias => 0x6d61_7465_6269_6173,  // "matebias"
            Domain::PoseNoise => 0x6d61_7465_706f_7365, // "matepose"
            Domain::Lidar => 0x6d61_7465_6c69_6472,     // "matelidr"
        }
    }
}

/// A uniform draw in [0, 1) named by `fields` and the draw's `index`.
pub(crate) fn uniform(domain: Domain, fields: &[u64], index: u64) -> f64 {
    let mut h = domain.constant();
    for &v in fields.iter().chain(std::iter::once(&index)) {
        h = splitmix64(h ^ v);
    }
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// A standard normal draw (Box–Muller over draws `2·index` and `2·index + 1`).
pub(crate) fn normal(domain: Domain, fields: &[u64], index: u64) -> f64 {
    let u1 = uniform(domain, fields, 2 * index);
    let u2 = uniform(domain, fields, 2 * index + 1);
    // 1 − u1 is in (0, 1], so the logarithm is finite.
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_have_unit_variance_and_zero_mean() {
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|i| normal(Domain::PoseNoise, &[3], i)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn domains_do_not_share_draws() {
        let a = uniform(Domain::Link, &[1, 2], 0);
        let b = uniform(Domain::Lidar, &[1, 2], 0);
        assert_ne!(a, b);
        assert_eq!(a, uniform(Domain::Link, &[1, 2], 0));
    }
}
