//! Percentile bootstrap intervals of a mean over episodes. The drivers of one episode share its
//! traffic, so they are not independent draws: the resampling unit is the episode (a cluster
//! bootstrap), each resample the mean over every value of the episodes it drew.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Resamples per interval.
const RESAMPLES: usize = 2000;
/// The resampling stream's seed: the same tables from the same episodes.
const SEED: u64 = 0x6d61_7465;

/// The central 95 % interval of the mean over all values, resampling whole `episodes` (each
/// the values of one episode's drivers); None without a value.
pub fn mean_interval(episodes: &[Vec<f64>]) -> Option<[f64; 2]> {
    let episodes: Vec<&Vec<f64>> = episodes.iter().filter(|e| !e.is_empty()).collect();
    if episodes.is_empty() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            let (mut sum, mut n) = (0.0, 0usize);
            for _ in 0..episodes.len() {
                let e = episodes[rng.random_range(0..episodes.len())];
                sum += e.iter().sum::<f64>();
                n += e.len();
            }
            sum / n as f64
        })
        .collect();
    means.sort_unstable_by(f64::total_cmp);
    let at = |q: f64| means[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    Some([at(0.025), at(0.975)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_holds_the_mean_and_narrows_with_more_episodes() {
        let episode = |k: usize| vec![(k % 4) as f64 / 3.0, ((k + 1) % 4) as f64 / 3.0];
        let few: Vec<Vec<f64>> = (0..10).map(episode).collect();
        let many: Vec<Vec<f64>> = (0..400).map(episode).collect();
        let mean = |e: &[Vec<f64>]| e.iter().flatten().sum::<f64>() / (2 * e.len()) as f64;
        let [lo, hi] = mean_interval(&few).unwrap();
        assert!(lo < mean(&few) && mean(&few) < hi, "{lo} {hi}");
        let [lo_many, hi_many] = mean_interval(&many).unwrap();
        assert!(lo_many < mean(&many) && mean(&many) < hi_many);
        assert!(
            hi_many - lo_many < (hi - lo) / 3.0,
            "{lo_many} {hi_many} vs {lo} {hi}"
        );
        // Every episode alike: no spread at all.
        assert_eq!(mean_interval(&vec![vec![0.5, 0.5]; 5]), Some([0.5, 0.5]));
        assert_eq!(mean_interval(&[vec![], vec![]]), None);
    }
}
