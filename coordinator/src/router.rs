//! `coordinator router`: the Zenoh router of a run whose processes are on several hosts, so
//! that none needs zenohd. It is the router `coordinator run` embeds
//! ([`mate_net::NetSettings::router_config`]: router mode, multicast scouting and gossip off)
//! on the endpoints of `--listen`; every `sim-server serve` and `agent run` connects to it as a
//! client. It routes until its shutdown future resolves (SIGINT or SIGTERM in the binary).

use mate_net::NetSettings;
use std::future::Future;

/// How the line the router prints once it listens begins; the endpoints follow.
pub const LISTENING: &str = "router listening on";

#[derive(Debug, thiserror::Error)]
pub enum RouterError {
    #[error("--listen: a router needs an endpoint to listen on, e.g. tcp/0.0.0.0:7447")]
    NoListen,
    #[error(transparent)]
    Net(#[from] mate_net::NetError),
    #[error("router on {endpoints}: {reason}")]
    Open { endpoints: String, reason: String },
}

/// Opens a router on `net.listen` (and to `net.connect`, other routers, if any), hands
/// `listening` the line to print once every listener is bound ([`LISTENING`] and the
/// endpoints), and routes until `shutdown` resolves.
pub async fn run(
    net: &NetSettings,
    shutdown: impl Future<Output = ()>,
    listening: &mut dyn FnMut(&str),
) -> Result<(), RouterError> {
    if net.listen.is_empty() {
        return Err(RouterError::NoListen);
    }
    let endpoints = net.listen.join(", ");
    // zenoh::open returns once the listeners are bound, and fails if one cannot be (the
    // default `listen/timeout_ms` 0 and `listen/exit_on_failure` true).
    let session = zenoh::open(net.router_config()?)
        .await
        .map_err(|e| RouterError::Open {
            endpoints: endpoints.clone(),
            reason: e.to_string(),
        })?;
    listening(&format!("{LISTENING} {endpoints}"));
    shutdown.await;
    session.close().await.map_err(|e| RouterError::Open {
        endpoints,
        reason: format!("closing: {e}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // The router's routing is tested end to end with the real binaries: tests/hosts.rs.

    #[test]
    fn a_router_needs_an_endpoint() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let r = rt.block_on(run(&NetSettings::default(), async {}, &mut |_| {}));
        assert!(matches!(r, Err(RouterError::NoListen)), "{r:?}");
    }
}
