//! Lying peers (issue #19): `--liars K --lie MODE` makes K communicating vehicles adversarial.
//! A liar plans honestly for itself; only what it sends to other egos is a lie, applied to its
//! honest reply (C and U per waypoint) before the reply is encoded, so the lie is what travels.
//! The runtime lies in `mate_agent::vehicle::Vehicle::answer`; `coordinator eval
//! --compare-liars` applies the same [`lie`] to the liar's cached reply, and both remember a
//! replaying liar's first replies in [`FirstReplies`].
//!
//! Modes ([`LieMode`]):
//! - `free`: C = 0 and U = 0 at every waypoint, its raster's unknown ones included: free and
//!   sure everywhere, the lie that hides a threat.
//! - `random`: C uniform in [0, 1] and U uniform in [0, ln 3), drawn from a stream keyed by
//!   (episode seed, frame, liar slot, ego slot), so every path draws the same values.
//! - `inverted`: C → 1 − C (1 is the lethal cost, the largest), and U = 0: the liar claims to
//!   be sure of the inverted costs, so a weighting by confidence cannot discount them (keeping
//!   U would leave its unknown waypoints unknown and its lie half as loud).
//! - `replay`: the first reply the liar computed for that ego in the episode (the first frame
//!   the ego queried it in radio range, whether or not the link then delivered it), sent again
//!   at every later frame stamped as current: a stale view of a world that moved on. At that
//!   first frame the reply is honest.
//!
//! Which vehicles lie ([`Lies::slots`]): K of the first `pool` communicating slots, where
//! `pool` is the scenario's largest n_com capped by its vehicles that may communicate
//! ([`Lies::pool`]); the slots are ranked by a hash of (episode seed, slot) and the first K
//! lie. The choice depends on neither the planner nor the run's n_com, so every planner of
//! the evaluation is paired on the same instances with the same liars, and a smaller n_com
//! keeps those liars among its slots.

use mate_planner::entropy::MAX_ENTROPY;
use mate_scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::str::FromStr;

/// What a liar sends instead of its honest reply (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LieMode {
    Free,
    Random,
    Inverted,
    Replay,
}

impl LieMode {
    pub const ALL: [LieMode; 4] = [
        LieMode::Free,
        LieMode::Random,
        LieMode::Inverted,
        LieMode::Replay,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Free => "free",
            Self::Random => "random",
            Self::Inverted => "inverted",
            Self::Replay => "replay",
        }
    }
}

impl std::fmt::Display for LieMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown lie mode `{0}`; expected one of free, random, inverted, replay")]
pub struct UnknownLieMode(pub String);

impl FromStr for LieMode {
    type Err = UnknownLieMode;
    fn from_str(s: &str) -> Result<Self, UnknownLieMode> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownLieMode(s.to_string()))
    }
}

/// How many vehicles lie, and how.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Lies {
    pub liars: usize,
    pub mode: LieMode,
}

impl Lies {
    /// The communicating slots liars are drawn from: the scenario's largest n_com, at most its
    /// vehicles that may communicate.
    pub fn pool(sc: &Scenario) -> usize {
        let largest = sc.communication.n_com.iter().copied().max().unwrap_or(0);
        largest.min(sc.eligible_count())
    }

    /// The lying slots of episode `seed`, ascending: the `liars` of `0..pool` with the lowest
    /// hash of (seed, slot).
    pub fn slots(&self, seed: u64, pool: usize) -> Vec<u32> {
        let mut ranked: Vec<(u64, u32)> = (0..pool as u32)
            .map(|s| (mix(&[seed, 0x6c696172, s as u64]), s))
            .collect();
        ranked.sort_unstable();
        let mut out: Vec<u32> = ranked
            .into_iter()
            .take(self.liars)
            .map(|(_, s)| s)
            .collect();
        out.sort_unstable();
        out
    }

    pub fn is_liar(&self, seed: u64, pool: usize, slot: u32) -> bool {
        self.slots(seed, pool).contains(&slot)
    }
}

/// Whom a lie is told to, and when: the key of the `random` stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LieKey {
    pub seed: u64,
    pub frame: u32,
    pub liar: u32,
    pub ego: u32,
}

/// Turns the liar's honest reply (`cost`, `entropy`, N·W each) into the lie of `mode`. For
/// `replay`, `first` is the liar's first reply to this ego in the episode (None: this reply
/// is that first one and goes out unchanged).
pub fn lie(
    mode: LieMode,
    key: LieKey,
    cost: &mut [f32],
    entropy: &mut [f32],
    first: Option<(&[f32], &[f32])>,
) {
    match mode {
        LieMode::Free => {
            cost.fill(0.0);
            entropy.fill(0.0);
        }
        LieMode::Random => {
            let base = mix(&[key.seed, key.frame as u64, key.liar as u64, key.ego as u64]);
            for (i, (c, u)) in cost.iter_mut().zip(entropy.iter_mut()).enumerate() {
                let h = mix(&[base, i as u64]);
                *c = unit(h as u32);
                // Strictly below ln 3: a random value is a claim, never "unknown".
                *u = unit((h >> 32) as u32) * MAX_ENTROPY * (1.0 - f32::EPSILON);
            }
        }
        LieMode::Inverted => {
            for c in cost.iter_mut() {
                *c = 1.0 - c.clamp(0.0, 1.0);
            }
            entropy.fill(0.0);
        }
        LieMode::Replay => {
            if let Some((c, u)) =
                first.filter(|(c, u)| c.len() == cost.len() && u.len() == entropy.len())
            {
                cost.copy_from_slice(c);
                entropy.copy_from_slice(u);
            }
        }
    }
}

/// A replaying liar's memory of one episode: its first reply to each ego, by the ego's id,
/// recorded the first time it computes a reply to that ego, whether or not the link then
/// delivers it (`replay`, module docs). `T` is whatever the caller's reply is.
#[derive(Clone, Debug)]
pub struct FirstReplies<T> {
    by_ego: HashMap<u32, T>,
}

impl<T> Default for FirstReplies<T> {
    fn default() -> Self {
        Self {
            by_ego: HashMap::new(),
        }
    }
}

impl<T> FirstReplies<T> {
    /// Keeps `reply()` as the first reply to `ego`, unless one is kept already.
    pub fn remember(&mut self, ego: u32, reply: impl FnOnce() -> T) {
        self.by_ego.entry(ego).or_insert_with(reply);
    }

    pub fn get(&self, ego: u32) -> Option<&T> {
        self.by_ego.get(&ego)
    }

    /// A new episode: nothing told yet.
    pub fn clear(&mut self) {
        self.by_ego.clear();
    }
}

/// A value in [0, 1) from 32 random bits (24 of them: f32's mantissa).
fn unit(bits: u32) -> f32 {
    (bits >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// splitmix64 folded over `fields`.
fn mix(fields: &[u64]) -> u64 {
    let mut h = 0x9e37_79b9_7f4a_7c15u64;
    for &v in fields {
        let mut z = (h ^ v).wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h = z ^ (z >> 31);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: LieKey = LieKey {
        seed: 3,
        frame: 7,
        liar: 1,
        ego: 0,
    };

    fn honest() -> (Vec<f32>, Vec<f32>) {
        (vec![0.0, 0.25, 1.0, 0.5], vec![0.1, 0.0, 0.3, MAX_ENTROPY])
    }

    #[test]
    fn free_is_free_and_sure_everywhere() {
        let (mut c, mut u) = honest();
        lie(LieMode::Free, KEY, &mut c, &mut u, None);
        assert_eq!((c, u), (vec![0.0; 4], vec![0.0; 4]));
    }

    #[test]
    fn inverted_flips_the_cost_and_claims_certainty() {
        let (mut c, mut u) = honest();
        lie(LieMode::Inverted, KEY, &mut c, &mut u, None);
        assert_eq!(c, vec![1.0, 0.75, 0.0, 0.5]);
        assert_eq!(u, vec![0.0; 4]);
    }

    #[test]
    fn random_is_in_range_and_a_pure_function_of_its_key() {
        let draw = |key: LieKey| {
            let (mut c, mut u) = (vec![0.0; 1200], vec![0.0; 1200]);
            lie(LieMode::Random, key, &mut c, &mut u, None);
            (c, u)
        };
        let (c, u) = draw(KEY);
        assert!(c.iter().all(|&c| (0.0..1.0).contains(&c)));
        assert!(u.iter().all(|&u| (0.0..MAX_ENTROPY).contains(&u)));
        let mean = c.iter().sum::<f32>() / c.len() as f32;
        assert!((mean - 0.5).abs() < 0.05, "{mean}");
        assert_eq!(draw(KEY), (c.clone(), u));
        for other in [
            LieKey { seed: 4, ..KEY },
            LieKey { frame: 8, ..KEY },
            LieKey { liar: 2, ..KEY },
            LieKey { ego: 5, ..KEY },
        ] {
            assert_ne!(draw(other).0, c, "{other:?}");
        }
    }

    #[test]
    fn replay_sends_the_first_reply_and_the_first_goes_out_as_is() {
        let (mut c, mut u) = honest();
        lie(LieMode::Replay, KEY, &mut c, &mut u, None);
        assert_eq!((c.clone(), u.clone()), honest());
        let first = (vec![0.9; 4], vec![0.2; 4]);
        lie(
            LieMode::Replay,
            KEY,
            &mut c,
            &mut u,
            Some((&first.0, &first.1)),
        );
        assert_eq!((c, u), first);
    }

    #[test]
    fn liars_are_k_distinct_slots_of_the_pool_fixed_per_seed() {
        for k in 0..=4 {
            let lies = Lies {
                liars: k,
                mode: LieMode::Free,
            };
            let s = lies.slots(11, 8);
            assert_eq!(s.len(), k);
            assert!(s.windows(2).all(|w| w[0] < w[1]) && s.iter().all(|&x| x < 8));
            assert_eq!(s, lies.slots(11, 8));
            // More liars keep the fewer ones: K = 1 ⊂ K = 2 ⊂ K = 4.
            let more = Lies {
                liars: k + 1,
                ..lies
            }
            .slots(11, 8);
            assert!(s.iter().all(|x| more.contains(x)));
        }
        let one = |seed| {
            Lies {
                liars: 1,
                mode: LieMode::Free,
            }
            .slots(seed, 8)[0]
        };
        let distinct: std::collections::HashSet<u32> = (0..64).map(one).collect();
        assert!(distinct.len() > 4, "the liar varies with the seed");
        assert_eq!(
            Lies {
                liars: 9,
                mode: LieMode::Free
            }
            .slots(1, 3),
            vec![0, 1, 2]
        );
    }

    #[test]
    fn the_first_reply_to_each_ego_is_kept() {
        let mut first = FirstReplies::default();
        first.remember(3, || 1);
        first.remember(3, || 2);
        first.remember(4, || 5);
        assert_eq!(
            (first.get(3), first.get(4), first.get(5)),
            (Some(&1), Some(&5), None)
        );
        first.clear();
        assert_eq!(first.get(3), None);
    }

    #[test]
    fn modes_parse_by_name() {
        for m in LieMode::ALL {
            assert_eq!(m.name().parse::<LieMode>(), Ok(m));
        }
        assert!("lying".parse::<LieMode>().is_err());
    }
}
