//! Spatial routing of the exchange: the key expressions a query and its replies travel on
//! carry where the vehicles are, so that Zenoh's router delivers an ego's query only to the
//! agents that may be in its radio range. The receiver's [`crate::vehicle::VehicleConfig::in_range`] stays the
//! exact test; routing only has to never leave out a peer that passes it. [`Routing::Flat`]
//! keeps the old way, every query to every agent of the run (`mate_wire::keys` has both).
//!
//! # The rule
//! The world is a grid of square cells of side `cell_m`; a pose is in cell
//! (⌊x / cell_m⌋, ⌊y / cell_m⌋). On every observation an agent serves every cell that meets
//! the disc of radius `radio_range + reach` around its pose estimate (the pose its in-range
//! check uses), declaring the cells newly needed before it undeclares those no longer needed
//! ([`Queryables::follow`]); an ego asks the cell of the pose in its query (flat at an
//! episode's first planning frame, below). `reach` bounds how
//! far a pose estimate moves between two perception frames ([`reach`]).
//!
//! # Why no reply is lost
//! A peer answers an ego's frame-k query iff the ego's pose lies within `radio_range` of the
//! peer's pose at k. The peer may still be at frame k−1 when the query reaches the router, but
//! every point within `radio_range` of its pose at k lies within `radio_range + reach` of its
//! pose at k−1, so the ego's cell was served at k−1, and is at k too.
//!
//! The declaration had the time to reach the router when frame k−1 was a planning frame: a
//! peer declares a frame's cells before it forecasts, answers or publishes anything of that
//! frame, and the sim-server sends frame k only once every planner published its frame-(k−1)
//! plan; vehicles that do not plan do not move (static, or arrived), so their cells change by
//! pose noise alone, which `reach` covers between any two frames.
//!
//! Outside the planning window (`mate_sim::scoring::in_planning_window`) the sim-server does
//! not wait: an episode's frames 0..t_past−1 reach the agents in a burst, and a peer slowed by
//! the others' forecasts may still serve the last episode's cells when an ego asks at frame
//! t_past − 1 (measured: City with 25 agents on 2 cores lost 1 to 3 replies per ego at that
//! frame, none elsewhere). So every agent also serves the flat key, and an ego whose previous
//! frame was not a planning frame of the same episode asks flat ([`query_key`]); a peer holds
//! that query until it has taken the frame, as under flat routing.
//!
//! # Cell size
//! A query reaches every agent serving its cell: those in radio range, and some up to
//! `radio_range + reach + cell_m·√2` away, which decline it. Smaller cells deliver fewer such
//! queries but need more queryables and more (un)declarations per frame. At 60 m range and 8 m
//! reach (CrissCross, 14 m/s), moving 7 m a frame: 15 m cells → 84 queryables, 10
//! (un)declarations per frame, and the area whose queries arrive is 1.66 × the area in range;
//! 30 m → 26, 2.7 and 2.09 × ; 60 m → 10, 0.9 and 3.07 ×. A declined query costs its ~100
//! bytes, never a reply, so the default is radio_range / 2 ([`SpatialRouting::DEFAULT_CELLS_PER_RANGE`]).

use mate_scenario::Scenario;
use mate_wire::{Pose2, keys};
use std::collections::BTreeMap;
use tokio::sync::mpsc;

/// Grid cell (cx, cy) of the spatial routing.
pub type Cell = (i64, i64);

/// How an ego's query finds its peers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Routing {
    /// Every query reaches every agent of the run, which checks the range itself.
    Flat,
    /// Queries reach the agents serving the ego's cell.
    Spatial(SpatialRouting),
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RoutingError {
    #[error("routing cells of {0} m: give a finite size above 0")]
    CellSize(f64),
    #[error(
        "routing cells of {cell_m} m serve {cells} cells per agent (more than {max}); give larger cells"
    )]
    TooManyCells {
        cell_m: f64,
        cells: usize,
        max: usize,
    },
}

/// The cell rule of one run: every agent and ego of the run must use the same.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialRouting {
    /// Side of a cell, metres.
    pub cell_m: f64,
    pub radio_range: f64,
    /// How far a pose estimate moves in one perception frame, at most ([`reach`]).
    pub reach: f64,
}

impl SpatialRouting {
    /// The default cell is the radio range over this.
    pub const DEFAULT_CELLS_PER_RANGE: f64 = 2.0;
    /// Cells one agent may serve: keeps a typo such as `--routing-cell-m 0.01` from declaring
    /// millions of queryables.
    pub const MAX_CELLS: usize = 4096;

    pub fn new(radio_range: f64, reach: f64, cell_m: f64) -> Result<Self, RoutingError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(RoutingError::CellSize(cell_m));
        }
        let r = Self {
            cell_m,
            radio_range,
            reach,
        };
        let side = (2.0 * r.radius() / cell_m).ceil() + 1.0;
        if side * side > Self::MAX_CELLS as f64 {
            return Err(RoutingError::TooManyCells {
                cell_m,
                cells: (side * side) as usize,
                max: Self::MAX_CELLS,
            });
        }
        Ok(r)
    }

    /// The scenario's radio range and [`reach`], cells of `cell_m` (default: range / 2).
    pub fn from_scenario(sc: &Scenario, cell_m: Option<f64>) -> Result<Self, RoutingError> {
        let range = sc.communication.radio_range;
        Self::new(
            range,
            reach(sc),
            cell_m.unwrap_or(range / Self::DEFAULT_CELLS_PER_RANGE),
        )
    }

    /// Radius of the disc whose cells an agent serves.
    pub fn radius(&self) -> f64 {
        self.radio_range + self.reach
    }

    pub fn cell_of(&self, p: &Pose2) -> Cell {
        (
            (p.x / self.cell_m).floor() as i64,
            (p.y / self.cell_m).floor() as i64,
        )
    }

    /// Distance from `p` to the nearest point of `cell` (0 inside it).
    pub fn distance_to(&self, p: &Pose2, (cx, cy): Cell) -> f64 {
        let c = self.cell_m;
        let dx = (cx as f64 * c - p.x)
            .max(p.x - (cx + 1) as f64 * c)
            .max(0.0);
        let dy = (cy as f64 * c - p.y)
            .max(p.y - (cy + 1) as f64 * c)
            .max(0.0);
        dx.hypot(dy)
    }

    /// The cells an agent at `p` serves: those meeting the disc of [`Self::radius`] around it.
    pub fn served(&self, p: &Pose2) -> Vec<Cell> {
        let r = self.radius();
        let lo = self.cell_of(&Pose2::new(p.x - r, p.y - r, 0.0));
        let hi = self.cell_of(&Pose2::new(p.x + r, p.y + r, 0.0));
        (lo.0..=hi.0)
            .flat_map(|cx| (lo.1..=hi.1).map(move |cy| (cx, cy)))
            .filter(|&c| self.distance_to(p, c) <= r)
            .collect()
    }
}

/// How far a vehicle's pose estimate moves in one perception frame, at most: the fastest
/// group's top speed × `frame_dt`, plus the pose noise, plus 1 m. The estimate is the truth
/// plus a bias fixed over the episode and noise drawn afresh every frame, σ_m·√(1 − bias_share)
/// per axis (`mate_scenario::PoseNoise`): between two frames the bias cancels and the noise
/// difference has σ_m·√(2(1 − bias_share)) per axis, whose length exceeds 6 of those with
/// probability e⁻¹⁸ ≈ 1.5·10⁻⁸ per vehicle and frame (6·σ_m at the default share, 0.5).
pub fn reach(sc: &Scenario) -> f64 {
    let top_speed = sc
        .groups
        .iter()
        .filter(|g| !g.is_static())
        .filter_map(|g| g.speed.map(|[_, high]| high))
        .fold(0.0, f64::max);
    let noise = &sc.conditions.pose_noise;
    let jitter = 6.0 * noise.sigma_m * (2.0 * (1.0 - noise.bias_share.clamp(0.0, 1.0))).sqrt();
    top_speed * sc.timing.frame_dt + jitter + 1.0
}

/// The key ego `ego` at `ego_pose` asks its peers on. `after_planning_frame`: the ego's
/// previous frame was a planning frame of the same episode, so every peer that moves has
/// served its cells of that frame (module docs); otherwise the ego asks every agent.
pub fn query_key(
    routing: &Routing,
    run: &str,
    (ego, ego_pose): (u32, &Pose2),
    after_planning_frame: bool,
) -> String {
    match routing {
        Routing::Spatial(s) if after_planning_frame => {
            keys::eval_cell_query(run, s.cell_of(ego_pose), ego)
        }
        _ => keys::eval_all(run, ego),
    }
}

/// A query as it came in, with the cell of the queryable it came through (`None`: flat).
pub struct Incoming {
    pub cell: Option<Cell>,
    pub query: zenoh::query::Query,
}

/// One agent's queryables: the flat one, and under spatial routing one per served cell, all
/// feeding one channel.
pub struct Queryables {
    session: zenoh::Session,
    run: String,
    id: u32,
    routing: Routing,
    _flat: zenoh::query::Queryable<()>,
    cells: BTreeMap<Cell, zenoh::query::Queryable<()>>,
    tx: mpsc::UnboundedSender<Incoming>,
    /// Cell queryables declared and undeclared so far.
    pub changes: u64,
}

impl Queryables {
    /// Agent `id`'s flat queryable (its cells come with [`Self::follow`]) and the channel its
    /// queries arrive on.
    pub async fn declare(
        session: &zenoh::Session,
        run: &str,
        id: u32,
        routing: Routing,
    ) -> zenoh::Result<(Self, mpsc::UnboundedReceiver<Incoming>)> {
        let (tx, rx) = mpsc::unbounded_channel();
        let flat = declare_one(session, keys::eval(run, id), None, &tx).await?;
        let me = Self {
            session: session.clone(),
            run: run.to_string(),
            id,
            routing,
            _flat: flat,
            cells: BTreeMap::new(),
            tx,
            changes: 0,
        };
        Ok((me, rx))
    }

    /// Serves the cells around `pose` (nothing to do under flat routing): the new ones first,
    /// so that no cell needed now is ever missing, then drops the others.
    pub async fn follow(&mut self, pose: &Pose2) -> zenoh::Result<()> {
        let Routing::Spatial(rule) = self.routing else {
            return Ok(());
        };
        let needed = rule.served(pose);
        for &cell in &needed {
            if !self.cells.contains_key(&cell) {
                let key = keys::eval_cell(&self.run, cell, self.id);
                let q = declare_one(&self.session, key, Some(cell), &self.tx).await?;
                self.cells.insert(cell, q);
                self.changes += 1;
            }
        }
        let stale: Vec<Cell> = (self.cells.keys())
            .filter(|c| !needed.contains(c))
            .copied()
            .collect();
        for cell in stale {
            if let Some(q) = self.cells.remove(&cell) {
                q.undeclare().await?;
                self.changes += 1;
            }
        }
        Ok(())
    }

    pub fn served_cells(&self) -> impl Iterator<Item = Cell> + '_ {
        self.cells.keys().copied()
    }

    /// Whether to answer a query that came through `cell` from ego `ego` at `ego_pose`, and
    /// on which key: the queryable's own, to that ego. A query on a wildcard over cells comes
    /// through every served cell it covers; only the ego's own cell answers it, so each peer
    /// answers once.
    pub fn reply_key(&self, cell: Option<Cell>, (ego, ego_pose): (u32, &Pose2)) -> Option<String> {
        match (self.routing, cell) {
            (Routing::Flat, _) | (_, None) => Some(keys::eval_reply(&self.run, self.id, ego)),
            (Routing::Spatial(rule), Some(c)) => (rule.cell_of(ego_pose) == c)
                .then(|| keys::eval_cell_reply(&self.run, c, self.id, ego)),
        }
    }
}

async fn declare_one(
    session: &zenoh::Session,
    key: String,
    cell: Option<Cell>,
    tx: &mpsc::UnboundedSender<Incoming>,
) -> zenoh::Result<zenoh::query::Queryable<()>> {
    let tx = tx.clone();
    session
        .declare_queryable(key)
        .callback(move |query| {
            // The receiver is gone only when the node is ending.
            let _ = tx.send(Incoming { cell, query });
        })
        .await
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic uniform draw in [0, 1) (splitmix64), so that the test needs no crate.
    struct Draws(u64);

    impl Draws {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }

        fn within(&mut self, centre: &Pose2, r: f64) -> Pose2 {
            let (d, a) = (r * self.next().sqrt(), std::f64::consts::TAU * self.next());
            Pose2::new(centre.x + d * a.cos(), centre.y + d * a.sin(), 0.0)
        }
    }

    fn crisscross() -> Scenario {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/crisscross.yaml");
        Scenario::load(file).unwrap()
    }

    #[test]
    fn a_peer_in_range_serves_the_ego_s_cell_even_a_frame_late_and_a_far_one_does_not() {
        let mut draw = Draws(7);
        for cell_m in [7.0, 30.0, 45.0, 130.0] {
            let rule = SpatialRouting::new(60.0, 8.0, cell_m).unwrap();
            let far = rule.radio_range + rule.reach + rule.cell_m * std::f64::consts::SQRT_2;
            for _ in 0..2000 {
                let ego = Pose2::new(-1e3 + 2e3 * draw.next(), -1e3 + 2e3 * draw.next(), 0.0);
                let cell = rule.cell_of(&ego);
                // A peer in range now, which declared its cells where it was a frame ago.
                let now = draw.within(&ego, rule.radio_range);
                let then = draw.within(&now, rule.reach);
                assert!(
                    rule.served(&now).contains(&cell),
                    "{ego:?} {now:?} {cell_m}"
                );
                assert!(
                    rule.served(&then).contains(&cell),
                    "{ego:?} {then:?} {cell_m}"
                );
                // A peer beyond range + reach + a cell's diagonal.
                let a = std::f64::consts::TAU * draw.next();
                let d = far * (1.0 + 1e-9) + 200.0 * draw.next();
                let away = Pose2::new(ego.x + d * a.cos(), ego.y + d * a.sin(), 0.0);
                assert!(
                    !rule.served(&away).contains(&cell),
                    "{ego:?} {away:?} {cell_m}"
                );
            }
        }
    }

    #[test]
    fn cells_hold_their_corners_and_negative_coordinates_floor() {
        let rule = SpatialRouting::new(60.0, 8.0, 30.0).unwrap();
        assert_eq!(rule.cell_of(&Pose2::new(0.0, 0.0, 0.0)), (0, 0));
        assert_eq!(rule.cell_of(&Pose2::new(-0.1, 29.99, 0.0)), (-1, 0));
        assert_eq!(rule.cell_of(&Pose2::new(-30.0, -30.1, 0.0)), (-1, -2));
        assert_eq!(rule.distance_to(&Pose2::new(15.0, 15.0, 0.0), (0, 0)), 0.0);
        assert_eq!(rule.distance_to(&Pose2::new(-3.0, 34.0, 0.0), (0, 0)), 5.0);
        // A disc of 68 m over 30 m cells: at most 6 × 6, fewer once the corners are cut.
        let n = rule.served(&Pose2::new(1.0, 2.0, 0.0)).len();
        assert!((20..=36).contains(&n), "{n}");
    }

    #[test]
    fn reach_is_the_top_speed_s_frame_plus_noise_and_a_metre() {
        let mut sc = crisscross();
        let top = 14.0 * sc.timing.frame_dt;
        assert!((reach(&sc) - (top + 1.0)).abs() < 1e-9, "{}", reach(&sc));
        sc.conditions.pose_noise.sigma_m = 0.5;
        sc.conditions.pose_noise.bias_share = 0.5;
        assert!((reach(&sc) - (top + 3.0 + 1.0)).abs() < 1e-9);
        sc.conditions.pose_noise.bias_share = 1.0;
        assert!(
            (reach(&sc) - (top + 1.0)).abs() < 1e-9,
            "a bias does not move"
        );
        let rule = SpatialRouting::from_scenario(&sc, None).unwrap();
        assert_eq!(rule.cell_m, sc.communication.radio_range / 2.0);
    }

    #[test]
    fn absurd_cells_are_refused() {
        assert!(SpatialRouting::new(60.0, 8.0, 0.0).is_err());
        assert!(SpatialRouting::new(60.0, 8.0, f64::NAN).is_err());
        assert!(matches!(
            SpatialRouting::new(60.0, 8.0, 0.5),
            Err(RoutingError::TooManyCells { .. })
        ));
    }
}
