//! The planners of the evaluation tables (`mate`, its ablations and references) and one value
//! per planner.

use mate_agent::vehicle::VehicleConfig;
use mate_exchange::FusionSpec;
use mate_planner::FusionRule;
use serde::{Deserialize, Serialize};
use std::ops::{Index, IndexMut};

/// A planner of the evaluation tables: who contributes to the fused cost and how. Each
/// ablation changes one thing of `mate`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Planner {
    /// What `agent run` does by default: the ego's map and every peer in radio range, the
    /// default fusion rule with its rank tolerance, footprint self-exclusion.
    Mate,
    /// The paper's eq. 6 as written: Σ C/U, plain argsort, same contributors.
    PaperEq6,
    /// `mate` without the rank tolerance (plain argsort).
    NoTolerance,
    /// `mate` with self-exclusion off: peers' maps still hold the querying ego.
    NoExclusion,
    /// `mate` with the ego's own map only: no exchange.
    EgoOnly,
    /// `mate` with every contributor's forecast replaced by the true future of what it sees
    /// now (itself and the vehicles in its lidar): exchange with a perfect forecaster.
    PerfectForecast,
    /// No map at all: always the dictionary's first candidate (keep speed). What the rank
    /// tolerance falls back to; shows how much a family rewards doing nothing.
    KeepSpeed,
}

impl Planner {
    /// Every planner, in the order of the tables and of [`PerPlanner`].
    pub const ALL: [Planner; 7] = [
        Planner::Mate,
        Planner::PaperEq6,
        Planner::NoTolerance,
        Planner::NoExclusion,
        Planner::EgoOnly,
        Planner::PerfectForecast,
        Planner::KeepSpeed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Mate => "mate",
            Self::PaperEq6 => "paper-eq6",
            Self::NoTolerance => "no-tolerance",
            Self::NoExclusion => "no-exclusion",
            Self::EgoOnly => "ego-only",
            Self::PerfectForecast => "perfect-forecast",
            Self::KeepSpeed => "keep-speed",
        }
    }

    /// How it fuses: the runtime's fusion ([`FusionSpec::of`]) but where the ablation says.
    pub fn fusion(self, cfg: &VehicleConfig) -> FusionSpec {
        let runtime = FusionSpec::of(&cfg.planner);
        match self {
            Self::PaperEq6 => FusionSpec::new(FusionRule::SumCostOverEntropy, 0.0),
            Self::NoTolerance => FusionSpec {
                tolerance: 0.0,
                ..runtime
            },
            _ => runtime,
        }
    }

    pub(super) fn exclusion(self) -> Exclusion {
        match self {
            Self::NoExclusion => Exclusion::Off,
            _ => Exclusion::Footprint,
        }
    }
}

/// One value per planner, serialised as an array in [`Planner::ALL`] order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PerPlanner<T>([T; Planner::ALL.len()]);

impl<T> PerPlanner<T> {
    pub fn from_fn(f: impl FnMut(Planner) -> T) -> Self {
        Self(Planner::ALL.map(f))
    }

    /// Every planner with its value, in [`Planner::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (Planner, &T)> {
        Planner::ALL.into_iter().zip(&self.0)
    }

    pub fn values(&self) -> impl Iterator<Item = &T> {
        self.0.iter()
    }

    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut T> {
        self.0.iter_mut()
    }
}

impl<T> Index<Planner> for PerPlanner<T> {
    type Output = T;

    fn index(&self, p: Planner) -> &T {
        // The variants are declared in `ALL` order (a test checks it).
        &self.0[p as usize]
    }
}

impl<T> IndexMut<Planner> for PerPlanner<T> {
    fn index_mut(&mut self, p: Planner) -> &mut T {
        &mut self.0[p as usize]
    }
}

/// The two self-exclusion modes replies are computed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Exclusion {
    Footprint,
    Off,
}

/// One value per self-exclusion mode.
#[derive(Clone, Debug)]
pub(super) struct PerExclusion<T> {
    pub(super) footprint: T,
    pub(super) off: T,
}

impl<T> PerExclusion<T> {
    pub(super) fn get(&self, mode: Exclusion) -> &T {
        match mode {
            Exclusion::Footprint => &self.footprint,
            Exclusion::Off => &self.off,
        }
    }
}
