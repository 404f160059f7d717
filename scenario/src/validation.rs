//! [`Scenario::validate`]: what the types cannot say (ranges, references between groups,
//! counts against the n_com sweep), one check per section. The first failure is the error;
//! it names the field and what it expects.

use crate::{
    Communication, Conditions, FIRST_TRAINING_SEED, GenerationConfig, Group, MapConfig, Pace,
    Region, Scenario, ScenarioError, SensorConfig, Suite, Timing,
};

impl Scenario {
    /// Checks what the types cannot: ranges, references and counts.
    pub fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let check = Check { file };
        check.suite(&self.suite)?;
        check.timing(&self.timing)?;
        check.sensors(&self.sensors)?;
        check.communication(&self.communication, self.eligible_count())?;
        check.map(&self.map)?;
        check.generation(&self.generation)?;
        check.conditions(&self.conditions, &self.sensors, &self.groups)?;
        check.groups(&self.groups)
    }
}

/// The checks of one file; every error it makes names that file.
struct Check<'a> {
    file: &'a str,
}

type Checked = Result<(), ScenarioError>;

impl Check<'_> {
    fn bad(&self, field: &str, expected: String) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            field: field.to_string(),
            expected,
        }
    }

    fn positive(&self, field: &str, v: f64) -> Checked {
        if is_positive(v) {
            Ok(())
        } else {
            Err(self.bad(field, format!("a positive number, got {v}")))
        }
    }

    fn range(&self, field: &str, r: [f64; 2], min: f64) -> Checked {
        if r.iter().all(|v| v.is_finite()) && r[0] >= min && r[0] <= r[1] {
            Ok(())
        } else {
            Err(self.bad(
                field,
                format!(
                    "[low, high] with {min} <= low <= high, got [{}, {}]",
                    r[0], r[1]
                ),
            ))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Checked {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.bad(field, format!("a number ≥ 0, got {v}")))
        }
    }

    fn probability(&self, field: &str, v: f64) -> Checked {
        if (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            Err(self.bad(field, format!("a probability in [0, 1], got {v}")))
        }
    }

    /// `sensors`: the lidar a degradation reduces; `groups`: the names it may apply to.
    fn conditions(&self, c: &Conditions, sensors: &SensorConfig, groups: &[Group]) -> Checked {
        let l = &c.link;
        self.non_negative("conditions.link.latency_ms", l.latency_ms)?;
        self.non_negative("conditions.link.jitter_ms", l.jitter_ms)?;
        self.probability("conditions.link.loss", l.loss)?;
        self.probability("conditions.link.loss_at_range", l.loss_at_range)?;
        self.positive("conditions.link.deadline_ms", l.deadline_ms)?;
        self.non_negative("conditions.link.send_budget_bps", l.send_budget_bps)?;
        let p = &c.pose_noise;
        self.non_negative("conditions.pose_noise.sigma_m", p.sigma_m)?;
        self.non_negative("conditions.pose_noise.sigma_deg", p.sigma_deg)?;
        self.probability("conditions.pose_noise.bias_share", p.bias_share)?;
        let d = &c.lidar;
        if let Some(r) = d.range_m
            && !(is_positive(r) && r <= sensors.lidar.range)
        {
            return Err(self.bad(
                "conditions.lidar.range_m",
                format!(
                    "a range in (0, sensors.lidar.range = {}] m, got {r}",
                    sensors.lidar.range
                ),
            ));
        }
        if let Some(b) = d.beams
            && !(1..=sensors.lidar.beams).contains(&b)
        {
            return Err(self.bad(
                "conditions.lidar.beams",
                format!(
                    "1 to sensors.lidar.beams = {} beams, got {b}",
                    sensors.lidar.beams
                ),
            ));
        }
        self.probability("conditions.lidar.dropout", d.dropout)?;
        self.probability("conditions.lidar.spurious", d.spurious)?;
        if let Some((i, g)) = d
            .groups
            .iter()
            .enumerate()
            .find(|(_, g)| !groups.iter().any(|group| &group.name == *g))
        {
            return Err(self.bad(
                &format!("conditions.lidar.groups[{i}]"),
                format!("the name of a group, got `{g}`"),
            ));
        }
        Ok(())
    }

    fn suite(&self, s: &Suite) -> Checked {
        let end = s.first_seed.saturating_add(s.episodes as u64);
        if s.episodes == 0 || end > FIRST_TRAINING_SEED {
            return Err(self.bad(
                "suite",
                format!(
                    "at least one episode, all seeds below the training seeds ({FIRST_TRAINING_SEED}); got first_seed {} and {} episodes",
                    s.first_seed, s.episodes
                ),
            ));
        }
        Ok(())
    }

    fn timing(&self, t: &Timing) -> Checked {
        self.positive("timing.dt", t.dt)?;
        self.positive("timing.frame_dt", t.frame_dt)?;
        let ratio = t.frame_dt / t.dt;
        if (ratio - ratio.round()).abs() > 1e-6 || ratio.round() < 1.0 {
            return Err(self.bad(
                "timing.frame_dt",
                format!(
                    "a whole multiple of timing.dt = {}, got {}",
                    t.dt, t.frame_dt
                ),
            ));
        }
        self.positive("timing.duration", t.duration)?;
        if t.duration / t.dt > 1e6 {
            return Err(self.bad(
                "timing.duration",
                "at most a million steps of timing.dt".into(),
            ));
        }
        if t.t_past == 0 || t.t_future == 0 {
            return Err(self.bad(
                "timing.t_past",
                "t_past and t_future of at least 1 frame".into(),
            ));
        }
        let needed = (t.t_past + t.t_future) as f64 * t.frame_dt;
        if t.duration + 1e-9 < needed {
            return Err(self.bad(
                "timing.duration",
                format!(
                    "at least (t_past + t_future) · frame_dt = {needed} s, got {}",
                    t.duration
                ),
            ));
        }
        Ok(())
    }

    fn sensors(&self, s: &SensorConfig) -> Checked {
        if s.lidar.beams == 0 || s.lidar.beams > 100_000 {
            return Err(self.bad(
                "sensors.lidar.beams",
                format!("1 to 100000 beams, got {}", s.lidar.beams),
            ));
        }
        self.positive("sensors.lidar.range", s.lidar.range)?;
        if s.raster.size < 2 || s.raster.size > 4096 {
            return Err(self.bad(
                "sensors.raster.size",
                format!("2 to 4096 cells, got {}", s.raster.size),
            ));
        }
        self.positive("sensors.raster.resolution", s.raster.resolution)
    }

    /// `eligible`: the vehicles allowed to communicate, the most any n_com can be.
    fn communication(&self, c: &Communication, eligible: usize) -> Checked {
        if !is_non_negative(c.radio_range) {
            return Err(self.bad(
                "communication.radio_range",
                format!("a distance >= 0, got {}", c.radio_range),
            ));
        }
        if c.n_com.is_empty() {
            return Err(self.bad(
                "communication.n_com",
                "a non-empty list of vehicle counts".into(),
            ));
        }
        for (i, &n) in c.n_com.iter().enumerate() {
            if n == 0 || n > eligible {
                return Err(self.bad(
                    &format!("communication.n_com[{i}]"),
                    format!("1 to {eligible} (the vehicles allowed to communicate), got {n}"),
                ));
            }
        }
        Ok(())
    }

    fn map(&self, m: &MapConfig) -> Checked {
        let e = &m.extent;
        if !(e.min[0] < e.max[0]
            && e.min[1] < e.max[1]
            && e.min.iter().chain(&e.max).all(|v| v.is_finite()))
        {
            return Err(self.bad("map.extent", "finite min below max on both axes".into()));
        }
        if let Some(j) = &m.junction {
            if !j.center.iter().all(|v| v.is_finite()) {
                return Err(self.bad(
                    "map.junction.center",
                    "a point of finite coordinates".into(),
                ));
            }
            self.positive("map.junction.road_half_width", j.road_half_width)?;
            self.positive("map.junction.block", j.block)?;
            if !is_non_negative(j.sidewalk) {
                return Err(self.bad(
                    "map.junction.sidewalk",
                    format!("a width >= 0, got {}", j.sidewalk),
                ));
            }
        }
        for (i, b) in m.buildings.iter().enumerate() {
            self.positive(
                &format!("map.buildings[{i}].size"),
                b.size[0].min(b.size[1]),
            )?;
            if !(b.center.iter().all(|v| v.is_finite()) && b.heading_deg.is_finite()) {
                return Err(self.bad(
                    &format!("map.buildings[{i}]"),
                    "a finite centre and heading".into(),
                ));
            }
        }
        Ok(())
    }

    fn generation(&self, g: &GenerationConfig) -> Checked {
        if !is_non_negative(g.clearance) {
            return Err(self.bad(
                "generation.clearance",
                format!("a gap >= 0 m, got {}", g.clearance),
            ));
        }
        for (field, v) in [
            ("max_redraws", g.max_redraws),
            ("max_attempts", g.max_attempts),
            ("placement_tries", g.placement_tries),
        ] {
            if v == 0 {
                return Err(self.bad(&format!("generation.{field}"), "at least 1".into()));
            }
        }
        Ok(())
    }

    fn groups(&self, groups: &[Group]) -> Checked {
        if groups.is_empty() {
            return Err(self.bad("groups", "at least one vehicle group".into()));
        }
        for (gi, grp) in groups.iter().enumerate() {
            let f = |name: &str| format!("groups[{gi}].{name}");
            let earlier = &groups[..gi];
            self.group(&f, grp, earlier)?;
            if grp.is_static() {
                self.static_group(&f, grp)?;
            } else {
                self.mobile_group(&f, grp, earlier)?;
            }
        }
        Ok(())
    }

    /// What every group needs; `f` makes the group's field paths, `earlier` are the groups
    /// listed before it.
    fn group(&self, f: &dyn Fn(&str) -> String, grp: &Group, earlier: &[Group]) -> Checked {
        if grp.name.is_empty() {
            return Err(self.bad(&f("name"), "a non-empty name".into()));
        }
        if earlier.iter().any(|o| o.name == grp.name) {
            return Err(self.bad(
                &f("name"),
                format!("a name no other group uses, `{}` is taken", grp.name),
            ));
        }
        if grp.count == 0 || grp.count > 10_000 {
            return Err(self.bad(
                &f("count"),
                format!("1 to 10000 vehicles, got {}", grp.count),
            ));
        }
        if grp.heading_deg.is_some_and(|h| !h.is_finite()) {
            return Err(self.bad(&f("heading_deg"), "a finite angle in degrees".into()));
        }
        let (l, w) = grp.footprint();
        self.positive(&f("length"), l)?;
        self.positive(&f("width"), w)?;
        if grp.communicating() > grp.count {
            return Err(self.bad(
                &f("communicating"),
                format!("at most count = {}, got {}", grp.count, grp.communicating()),
            ));
        }
        check_region(&grp.start, false).map_err(|m| self.bad(&f("start"), m))
    }

    /// Static vehicles and infrastructure have none of the fields that make a vehicle move.
    fn static_group(&self, f: &dyn Fn(&str) -> String, grp: &Group) -> Checked {
        for (name, present) in [
            ("goal", grp.goal.is_some()),
            ("speed", grp.speed.is_some()),
            ("delay", grp.delay.is_some()),
            ("speed_change_every", grp.speed_change_every.is_some()),
            ("pace", grp.pace.is_some()),
        ] {
            if present {
                return Err(self.bad(
                    &f(name),
                    "no such field on a static group (static vehicles and infrastructure do not move)".into(),
                ));
            }
        }
        Ok(())
    }

    fn mobile_group(&self, f: &dyn Fn(&str) -> String, grp: &Group, earlier: &[Group]) -> Checked {
        if grp.heading_deg.is_some() {
            return Err(self.bad(
                &f("heading_deg"),
                "no heading on a mobile group (it faces from start to goal); set `static: true` to park it".into(),
            ));
        }
        let Some(goal) = &grp.goal else {
            return Err(self.bad(
                &f("goal"),
                "a goal region for a mobile group (or `static: true`)".into(),
            ));
        };
        check_region(goal, true).map_err(|m| self.bad(&f("goal"), m))?;
        let Some(speed) = grp.speed else {
            return Err(self.bad(
                &f("speed"),
                "a speed range [low, high] in m/s for a mobile group".into(),
            ));
        };
        self.range(&f("speed"), speed, 0.0)?;
        self.positive(&f("speed"), speed[0])?;
        if let Some(d) = grp.delay {
            self.range(&f("delay"), d, 0.0)?;
        }
        if let Some(k) = grp.speed_change_every {
            self.positive(&f("speed_change_every"), k)?;
        }
        match &grp.pace {
            Some(_) if grp.delay.is_some() => Err(self.bad(
                &f("delay"),
                "either `delay` or `pace`, not both (pace sets the departure)".into(),
            )),
            Some(p) => self.pace(f, p, earlier),
            None => Ok(()),
        }
    }

    /// A pace refers to a mobile group listed earlier, whose first vehicle is timed first.
    fn pace(&self, f: &dyn Fn(&str) -> String, p: &Pace, earlier: &[Group]) -> Checked {
        match earlier.iter().find(|o| o.name == p.with) {
            Some(o) if !o.is_static() => {}
            Some(_) => {
                return Err(self.bad(
                    &f("pace.with"),
                    format!("a mobile group, `{}` is static", p.with),
                ));
            }
            None => {
                return Err(self.bad(
                    &f("pace.with"),
                    format!(
                        "the name of a mobile group listed before this one, got `{}`",
                        p.with
                    ),
                ));
            }
        }
        if !(p.offset[0].is_finite() && p.offset[1].is_finite() && p.offset[0] <= p.offset[1]) {
            return Err(self.bad(
                &f("pace.offset"),
                "[low, high] seconds with low <= high".into(),
            ));
        }
        Ok(())
    }
}

/// False for NaN and infinities as well as negatives.
fn is_non_negative(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

fn is_positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// What is wrong with a region, as the `expected` part of the error; `across` is relative to
/// a start, so only goals may use it.
fn check_region(r: &Region, is_goal: bool) -> Result<(), String> {
    let numbers: Vec<f64> = match r {
        Region::Point(p) => p.to_vec(),
        Region::Box { center, size } => [*center, *size].concat(),
        Region::Disc { center, radius } => vec![center[0], center[1], *radius],
        Region::Circle {
            center,
            radius,
            arc_deg,
        } => [
            center.as_slice(),
            &[*radius],
            &arc_deg.unwrap_or([0.0, 360.0]),
        ]
        .concat(),
        Region::Row {
            origin,
            step,
            jitter,
        } => [origin.as_slice(), step, &[*jitter]].concat(),
        Region::Grid {
            origin,
            step,
            row_step,
            size,
            ..
        } => [origin.as_slice(), step, row_step, size].concat(),
        Region::Across {
            center,
            radius,
            spread_deg,
        } => vec![center[0], center[1], *radius, *spread_deg],
    };
    if !numbers.iter().all(|v| v.is_finite()) {
        return Err("a region of finite numbers".into());
    }
    match r {
        Region::Box { size, .. } if !(is_non_negative(size[0]) && is_non_negative(size[1])) => {
            Err("a box with sizes >= 0".into())
        }
        Region::Disc { radius, .. } | Region::Circle { radius, .. } if !is_positive(*radius) => {
            Err(format!("a radius > 0, got {radius}"))
        }
        Region::Row { jitter, .. } if !is_non_negative(*jitter) => {
            Err("a row with jitter >= 0".into())
        }
        Region::Grid { columns, .. } if *columns == 0 => {
            Err("a grid with at least 1 column".into())
        }
        Region::Grid { size, .. } if !(is_non_negative(size[0]) && is_non_negative(size[1])) => {
            Err("a grid whose boxes have sizes >= 0".into())
        }
        Region::Across { .. } if !is_goal => Err(
            "one of point, box, disc, circle, row or grid (`across` is relative to a start: goals only)"
                .into(),
        ),
        Region::Across {
            radius, spread_deg, ..
        } if !(is_positive(*radius) && (0.0..=360.0).contains(spread_deg)) => {
            Err("an `across` region with radius > 0 and 0 <= spread_deg <= 360".into())
        }
        _ => Ok(()),
    }
}
