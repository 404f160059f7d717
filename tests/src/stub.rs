//! A real agent node in the test process with a stub forecaster, for the tests that speak to
//! it on the wire (faults.rs, security.rs, clock.rs): no model needed, and every cell free, so
//! that a plan's ranking moves only with the replies the test sends.

use mate_agent::forecaster::ForecasterError;
use mate_agent::node::NodeConfig;
use mate_agent::vehicle::{ForecastModel, Vehicle, VehicleConfig};
use mate_net::NetSettings;
use mate_planner::{DictionarySet, Forecast, PlannerConfig, ReplyEncoding};
use mate_wire::BevGrid;
use mate_wire::defaults::{CANDIDATES, WAYPOINTS};
use std::sync::Arc;
use std::time::Duration;

/// A forecaster that returns the same forecast whatever it is given.
pub struct Fixed(pub Forecast);

impl ForecastModel for Fixed {
    fn predict(&self, _: &[f32]) -> Result<Forecast, ForecasterError> {
        Ok(self.0.clone())
    }
}

/// A vehicle forecasting free cells everywhere, and what a test needs to talk to it.
pub struct StubVehicle {
    pub vehicle: Vehicle,
    pub set: Arc<DictionarySet>,
    /// How its node decodes replies (the planner's `reply_encoding`).
    pub encoding: ReplyEncoding,
    pub grid: BevGrid,
}

/// Vehicle `slot` on the default grid, 5 frames of history at 2 Hz, planning with `planner`.
pub fn stub_vehicle(slot: u32, planner: PlannerConfig) -> StubVehicle {
    let grid = BevGrid::default();
    let cfg = VehicleConfig {
        grid,
        t_past: 5,
        frame_dt: 0.5,
        radio_range: 60.0,
        link: Default::default(),
        pose_sigma: Default::default(),
        planner,
    };
    let encoding = cfg.planner.reply_encoding;
    let free = Forecast::from_labels(grid, &vec![0u8; 5 * grid.cells()]).expect("free forecast");
    let set = Arc::new(DictionarySet::new(Default::default()).expect("default dictionaries"));
    let vehicle =
        Vehicle::new(slot, cfg, set.clone(), Arc::new(Fixed(free))).expect("stub vehicle");
    StubVehicle {
        vehicle,
        set,
        encoding,
        grid,
    }
}

/// An honest node of run `run` on `net` (no flood, no stall, the query limit on) waiting
/// `query_deadline` for its peers.
pub fn node_config(run: &str, net: NetSettings, query_deadline: Duration) -> NodeConfig {
    NodeConfig {
        run: run.to_string(),
        net,
        query_deadline,
        cells: BevGrid::default().cells(),
        reply_values: CANDIDATES * WAYPOINTS,
        scenario: 0,
        query_limit: true,
        flood: 1,
        stall: Duration::ZERO,
    }
}

/// Awaits a future for at most a minute, failing the test past it: a wire test that hangs
/// fails fast instead.
#[macro_export]
macro_rules! ztimeout {
    ($f:expr) => {
        tokio::time::timeout(std::time::Duration::from_secs(60), $f)
            .await
            .expect("timed out")
    };
}
