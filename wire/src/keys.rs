//! Key expressions of one run (docs/design.md, "Data flow of one frame"). Agent ids are
//! communicating *slots* (0 = the first of the communicating order), not vehicle ids: the
//! vehicle in a slot changes per episode, the process does not.
//!
//! Queries travel one of two ways (`agent run --routing`, `mate_agent::routing`):
//! - spatial (the default): the world is a grid of square cells, and agent `id` serves cell
//!   (cx, cy) on [`eval_cell`], `mate/<run>/eval/<cx>/<cy>/<id>/*`, for every cell near
//!   enough to hear from. Ego E in cell C asks [`eval_cell_query`],
//!   `mate/<run>/eval/<Ccx>/<Ccy>/*/<E>`, so the router delivers it only to the agents serving C;
//! - flat: agent `id` serves [`eval`], `mate/<run>/agent/<id>/eval/*`, and ego E asks
//!   [`eval_all`], `mate/<run>/agent/*/eval/<E>`, reaching every agent of the run.
//!
//! Either way the asker is the last chunk of the query's key ([`asker_of`]), and a reply
//! carries the queryable's key with the asker filled in ([`eval_reply`], [`eval_cell_reply`]),
//! from which [`agent_id_of`] reads the peer. In a secure run only agent K may ask as K and
//! reply as K (`mate_net::secure`), so both identities come from the keys.

/// `mate/<run>/agent/<id>/obs`: sim-server → agent, one [`crate::message::Observation`] per frame.
pub fn obs(run: &str, id: u32) -> String {
    format!("mate/{run}/agent/{id}/obs")
}

/// `mate/<run>/agent/<id>/eval/*`: the queryable of agent `id` (flat routing).
pub fn eval(run: &str, id: u32) -> String {
    format!("mate/{run}/agent/{id}/eval/*")
}

/// `mate/<run>/agent/<id>/eval/<ego>`: agent `id`'s reply to ego `ego` (flat routing).
pub fn eval_reply(run: &str, id: u32, ego: u32) -> String {
    format!("mate/{run}/agent/{id}/eval/{ego}")
}

/// `mate/<run>/agent/*/eval/<ego>`: what ego `ego` queries, reaching every peer at once (flat
/// routing).
pub fn eval_all(run: &str, ego: u32) -> String {
    format!("mate/{run}/agent/*/eval/{ego}")
}

/// `mate/<run>/eval/<cx>/<cy>/<id>/*`: agent `id`'s queryable for the grid cell (cx, cy)
/// (spatial routing).
pub fn eval_cell(run: &str, (cx, cy): (i64, i64), id: u32) -> String {
    format!("mate/{run}/eval/{cx}/{cy}/{id}/*")
}

/// `mate/<run>/eval/<cx>/<cy>/<id>/<ego>`: agent `id`'s reply to ego `ego` in cell (cx, cy).
pub fn eval_cell_reply(run: &str, (cx, cy): (i64, i64), id: u32, ego: u32) -> String {
    format!("mate/{run}/eval/{cx}/{cy}/{id}/{ego}")
}

/// `mate/<run>/eval/<cx>/<cy>/*/<ego>`: what ego `ego` in cell (cx, cy) queries (spatial
/// routing).
pub fn eval_cell_query(run: &str, (cx, cy): (i64, i64), ego: u32) -> String {
    format!("mate/{run}/eval/{cx}/{cy}/*/{ego}")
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

/// The agent whose key this is: `<id>` of `mate/<run>/alive/<id>`, `mate/<run>/agent/<id>/…`
/// and of a reply, `mate/<run>/eval/<cx>/<cy>/<id>/<ego>`.
pub fn agent_id_of(key: &str) -> Option<u32> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["mate", _, "alive", id] => id.parse().ok(),
        ["mate", _, "agent", id, _] => id.parse().ok(),
        ["mate", _, "agent", id, "eval", ego] if ego.parse::<u32>().is_ok() => id.parse().ok(),
        ["mate", _, "eval", cx, cy, id, ego] if is_cell(cx, cy) && ego.parse::<u32>().is_ok() => {
            id.parse().ok()
        }
        _ => None,
    }
}

/// The ego asking on a query key, [`eval_all`] or [`eval_cell_query`].
pub fn asker_of(key: &str) -> Option<u32> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["mate", _, "agent", "*", "eval", ego] => ego.parse().ok(),
        ["mate", _, "eval", cx, cy, "*", ego] if is_cell(cx, cy) => ego.parse().ok(),
        _ => None,
    }
}

fn is_cell(cx: &str, cy: &str) -> bool {
    cx.parse::<i64>().is_ok() && cy.parse::<i64>().is_ok()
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
        assert_eq!(agent_id_of(&eval_reply("r1", 3, 4)), Some(3));
        assert_eq!(agent_id_of(&eval_cell_reply("r1", (-2, 5), 9, 4)), Some(9));
        assert_eq!(agent_id_of(&eval_cell_query("r1", (-2, 5), 4)), None);
        assert_eq!(agent_id_of(&eval_all("r1", 4)), None);
        assert_eq!(agent_id_of("mate/r1/eval/x/5/9/4"), None);
        assert_eq!(asker_of(&eval_all("r1", 4)), Some(4));
        assert_eq!(asker_of(&eval_cell_query("r1", (-2, 5), 7)), Some(7));
        assert_eq!(asker_of(&eval_reply("r1", 3, 4)), None);
        assert_eq!(asker_of("mate/r1/agent/*/eval/*"), None);
    }
}
