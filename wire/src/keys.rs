//! Key expressions of one run (docs/design.md, "Data flow of one frame"). Agent ids are
//! communicating *slots* (0 = the first of the communicating order), not vehicle ids: the
//! vehicle in a slot changes per episode, the process does not.
//!
//! Queries travel one of two ways (`agent run --routing`, `mate_agent::routing`):
//! - spatial (the default): the world is a grid of square cells, and agent `id` serves cell
//!   (cx, cy) on [`eval_cell`], `mate/<run>/eval/<cx>/<cy>/<id>`, for every cell near enough
//!   to hear from. An ego in cell E asks [`eval_cell_query`], `mate/<run>/eval/<Ecx>/<Ecy>/*`,
//!   so the router delivers it only to the agents serving E;
//! - flat: agent `id` serves [`eval`], `mate/<run>/agent/<id>/eval`, and an ego asks
//!   [`eval_all`], reaching every agent of the run.
//!
//! Either way a reply carries the key of the queryable it answers from, and
//! [`agent_id_of`] reads the peer from it.

/// `mate/<run>/agent/<id>/obs`: sim-server → agent, one [`crate::message::Observation`] per frame.
pub fn obs(run: &str, id: u32) -> String {
    format!("mate/{run}/agent/{id}/obs")
}

/// `mate/<run>/agent/<id>/eval`: the queryable of agent `id` (and the key its replies carry).
pub fn eval(run: &str, id: u32) -> String {
    format!("mate/{run}/agent/{id}/eval")
}

/// `mate/<run>/agent/*/eval`: what an ego queries, reaching every peer at once (flat routing).
pub fn eval_all(run: &str) -> String {
    format!("mate/{run}/agent/*/eval")
}

/// `mate/<run>/eval/<cx>/<cy>/<id>`: agent `id`'s queryable for the grid cell (cx, cy)
/// (spatial routing), and the key of its replies to queries from that cell.
pub fn eval_cell(run: &str, (cx, cy): (i64, i64), id: u32) -> String {
    format!("mate/{run}/eval/{cx}/{cy}/{id}")
}

/// `mate/<run>/eval/<cx>/<cy>/*`: what an ego in cell (cx, cy) queries (spatial routing).
pub fn eval_cell_query(run: &str, (cx, cy): (i64, i64)) -> String {
    format!("mate/{run}/eval/{cx}/{cy}/*")
}

/// `mate/<run>/agent/<id>/plan`: agent → sim-server, one [`crate::message::PlanMsg`] per planned frame.
pub fn plan(run: &str, id: u32) -> String {
    format!("mate/{run}/agent/{id}/plan")
}

pub fn plan_all(run: &str) -> String {
    format!("mate/{run}/agent/*/plan")
}

/// `mate/<run>/alive/<id>`: the liveliness token of agent `id`.
pub fn alive(run: &str, id: u32) -> String {
    format!("mate/{run}/alive/{id}")
}

pub fn alive_all(run: &str) -> String {
    format!("mate/{run}/alive/*")
}

/// `mate/<run>/control`: sim-server → agents, [`crate::message::Control`] (end of the run).
pub fn control(run: &str) -> String {
    format!("mate/{run}/control")
}

/// The agent id at the end of `mate/<run>/alive/<id>` or `mate/<run>/eval/<cx>/<cy>/<id>`,
/// or in `mate/<run>/agent/<id>/…`.
pub fn agent_id_of(key: &str) -> Option<u32> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["mate", _, "alive", id] => id.parse().ok(),
        ["mate", _, "agent", id, _] => id.parse().ok(),
        ["mate", _, "eval", cx, cy, id]
            if cx.parse::<i64>().is_ok() && cy.parse::<i64>().is_ok() =>
        {
            id.parse().ok()
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_through_keys() {
        assert_eq!(agent_id_of(&alive("r1", 7)), Some(7));
        assert_eq!(agent_id_of(&plan("r1", 12)), Some(12));
        assert_eq!(agent_id_of("mate/r1/agent/x/plan"), None);
        assert_eq!(agent_id_of("other"), None);
        assert_eq!(agent_id_of(&eval("r1", 3)), Some(3));
        assert_eq!(agent_id_of(&eval_cell("r1", (-2, 5), 9)), Some(9));
        assert_eq!(agent_id_of(&eval_cell_query("r1", (-2, 5))), None);
        assert_eq!(agent_id_of("mate/r1/eval/x/5/9"), None);
    }
}
