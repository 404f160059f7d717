//! Zenoh session configuration shared by every MATE process: [`NetSettings`] (what
//! `mate_cli::NetArgs`, the `--connect`/`--listen`/`--cfg` flags, converts into) and the
//! session's wire counters. Every process is a
//! *client* of one router, with multicast scouting and gossip off (they fail in containers and
//! CI) and the admin space on, so that a session can read its own transport counters (feature
//! `stats`) at `@/<zid>/client?_stats=true`.
//!
//! Why clients and not peers: measured with zenoh 1.10.2, peers with gossip off connect to the
//! router (the transport opens) but their declarations are not routed on to the other peers
//! ("Gossip is disabled: cannot de-duplicate data traversing region gateways"): a 3-vehicle
//! exchange got 0 replies as peers and every reply as clients, at the same cost per reply
//! (1.007 × payload on the wire). A client goes through its router by definition, which is
//! also what agents on several hosts need.
//!
//! A secure run ([`secure`]) makes every link mutual TLS (or authenticates it by user and
//! password) and adds the router's access control: [`NetSettings::credential`] for a client,
//! [`NetSettings::secure`] for the router.

pub mod secure;

use serde_json::Value;
use std::path::PathBuf;
use std::time::Duration;
use zenoh::Config;

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh config `{key}` = `{value}`: {reason}")]
    Config {
        key: String,
        value: String,
        reason: String,
    },
    #[error(
        "--cfg {0}: expected KEY:VALUE with VALUE in JSON5, e.g. --cfg 'transport/unicast/lowlatency:false'"
    )]
    CfgSyntax(String),
    #[error("no free loopback port: {0}")]
    Port(std::io::Error),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("admin space stats: {0}")]
    Stats(String),
    #[error("credentials {}: {reason}", path.display())]
    Credentials { path: PathBuf, reason: String },
}

/// Where a Zenoh session connects and listens, and any other setting.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NetSettings {
    /// Router endpoint(s) to connect to, e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// Endpoint(s) to listen on (routers).
    pub listen: Vec<String>,
    /// Any other zenoh setting, as `KEY:VALUE` with a JSON5 value.
    pub cfg: Vec<String>,
    /// A client's credential for a secure router: its certificate `<user>.pem` (its key
    /// beside it as `<user>.key`, the run's authority as `ca.pem` in the same directory), or
    /// its `user:password` file `<user>.cred` ([`secure::Credential`]).
    pub credential: Option<PathBuf>,
    /// A router's credentials directory ([`secure::write_credentials`]): it then admits only
    /// the processes of the run, each to its role ([`secure::access_control`]).
    pub secure: Option<PathBuf>,
}

impl NetSettings {
    pub fn connecting_to(endpoint: &str) -> Self {
        Self {
            connect: vec![endpoint.to_string()],
            ..Self::default()
        }
    }

    /// The configuration of a client session connected to the router(s) in `--connect`.
    pub fn client_config(&self) -> Result<Config, NetError> {
        let mut c = Config::default();
        insert(&mut c, "mode", "\"client\"")?;
        match &self.credential {
            Some(path) if path.extension().is_some_and(|e| e == "pem") => {
                let dir = path.parent().unwrap_or(std::path::Path::new("."));
                let key = path.with_extension("key");
                tls_files(&mut c, &dir.join(secure::tls::CA), "connect", (path, &key))?;
                only_tls(path, "--connect", &self.connect)?;
            }
            Some(path) => {
                let cred = secure::Credential::read(path)?;
                insert(
                    &mut c,
                    "transport/auth/usrpwd/user",
                    &json_string(&cred.user),
                )?;
                insert(
                    &mut c,
                    "transport/auth/usrpwd/password",
                    &json_string(&cred.password),
                )?;
            }
            None => {}
        }
        self.apply(&mut c)?;
        Ok(c)
    }

    /// The configuration of a router listening on `--listen`.
    pub fn router_config(&self) -> Result<Config, NetError> {
        let mut c = Config::default();
        insert(&mut c, "mode", "\"router\"")?;
        if let Some(dir) = &self.secure {
            let slots = secure::agent_slots(dir)?;
            let auth = secure::auth_of(dir);
            match auth {
                secure::Auth::Tls => {
                    let cert = dir.join(format!("{}.pem", secure::tls::ROUTER));
                    let key = cert.with_extension("key");
                    tls_files(&mut c, &dir.join(secure::tls::CA), "listen", (&cert, &key))?;
                    only_tls(dir, "--listen", &self.listen)?;
                }
                secure::Auth::Password => {
                    let dictionary = dir.join(secure::DICTIONARY);
                    insert(
                        &mut c,
                        "transport/auth/usrpwd/dictionary_file",
                        &json_string(&dictionary.display().to_string()),
                    )?;
                }
            }
            let acl = secure::access_control(&slots, auth).to_string();
            insert(&mut c, "access_control", &acl)?;
        }
        self.apply(&mut c)?;
        Ok(c)
    }

    fn apply(&self, c: &mut Config) -> Result<(), NetError> {
        // A client whose router went away tries its endpoints again from 0.5 s, backing off
        // to every 2 s, for as long as the session lives; once back, Zenoh declares its
        // subscribers, queryables and liveliness tokens again (a restarted `coordinator
        // router`, tests/tests/supervision.rs).
        insert(
            c,
            "connect/retry",
            "{period_init_ms: 500, period_max_ms: 2000, period_increase_factor: 2}",
        )?;
        insert(c, "scouting/multicast/enabled", "false")?;
        insert(c, "scouting/gossip/enabled", "false")?;
        insert(c, "adminspace/enabled", "true")?;
        insert(c, "connect/endpoints", &json_list(&self.connect))?;
        insert(c, "listen/endpoints", &json_list(&self.listen))?;
        for kv in &self.cfg {
            let (k, v) = kv
                .split_once(':')
                .ok_or_else(|| NetError::CfgSyntax(kv.clone()))?;
            insert(c, k, v)?;
        }
        Ok(())
    }
}

/// Mutual TLS with the run's authority `ca` and this side's certificate and key, for `side`
/// `connect` (a client) or `listen` (the router). Links close when a certificate expires.
fn tls_files(
    c: &mut Config,
    ca: &std::path::Path,
    side: &str,
    (cert, key): (&std::path::Path, &std::path::Path),
) -> Result<(), NetError> {
    let files = [
        ("root_ca_certificate", ca),
        (&format!("{side}_certificate"), cert),
        (&format!("{side}_private_key"), key),
    ];
    for (name, path) in files {
        // Zenoh reads them only when a link opens; a missing one is better said now.
        if !path.is_file() {
            return Err(NetError::Credentials {
                path: path.to_path_buf(),
                reason: "no such file".into(),
            });
        }
        let value = json_string(&path.display().to_string());
        insert(c, &format!("transport/link/tls/{name}"), &value)?;
    }
    insert(c, "transport/link/tls/enable_mtls", "true")?;
    insert(c, "transport/link/tls/close_link_on_expiration", "true")
}

/// A certificate secures `tls/` endpoints only; a `tcp/` one would carry the run in the clear.
fn only_tls(
    credentials: &std::path::Path,
    flag: &str,
    endpoints: &[String],
) -> Result<(), NetError> {
    match endpoints.iter().find(|e| !e.starts_with("tls/")) {
        Some(e) => Err(NetError::Credentials {
            path: credentials.to_path_buf(),
            reason: format!("TLS credentials need {flag} tls/HOST:PORT, not {e}"),
        }),
        None => Ok(()),
    }
}

fn json_string(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_default()
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".into())
}

fn insert(c: &mut Config, key: &str, value: &str) -> Result<(), NetError> {
    c.insert_json5(key, value).map_err(|e| NetError::Config {
        key: key.into(),
        value: value.into(),
        reason: e.to_string(),
    })
}

/// A loopback endpoint on a port that was free a moment ago (bound to :0, then released).
pub fn free_loopback_endpoint() -> Result<String, NetError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(NetError::Port)?;
    let port = listener.local_addr().map_err(NetError::Port)?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// A router on a free loopback port with the `--cfg` settings and the credentials directory
/// of `router` (what `coordinator run` embeds, and the tests start), and the settings of a
/// client session that reaches it. The router lives as long as its session.
pub async fn loopback_router(
    router: &NetSettings,
) -> Result<(zenoh::Session, NetSettings), NetError> {
    let mut endpoint = free_loopback_endpoint()?;
    if router
        .secure
        .as_deref()
        .is_some_and(|d| secure::auth_of(d) == secure::Auth::Tls)
    {
        endpoint = endpoint.replacen("tcp/", "tls/", 1);
    }
    let cfg = NetSettings {
        connect: Vec::new(),
        listen: vec![endpoint.clone()],
        credential: None,
        ..router.clone()
    }
    .router_config()?;
    let router = zenoh::open(cfg)
        .await
        .map_err(|e| NetError::Zenoh(format!("router on {endpoint}: {e}")))?;
    Ok((router, NetSettings::connecting_to(&endpoint)))
}

/// Bytes this session put on and took off the wire, from Zenoh's transport counters. They count
/// Zenoh frames (rx also the 2-byte TCP length prefix per batch), not TCP/IP headers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WireStats {
    pub tx_bytes: u64,
    pub rx_bytes: u64,
}

/// Reads this session's counters from its admin space, `@/<zid>/<mode>?_stats=true`.
pub async fn wire_stats(session: &zenoh::Session, mode: &str) -> Result<WireStats, NetError> {
    let key = format!("@/{}/{mode}", session.zid());
    let replies = session
        .get(format!("{key}?_stats=true"))
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| NetError::Zenoh(e.to_string()))?;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let json: Value = serde_json::from_slice(&sample.payload().to_bytes())
            .map_err(|e| NetError::Stats(e.to_string()))?;
        let stats = &json["stats"];
        let read = |k: &str| {
            stats[k].as_u64().ok_or_else(|| {
                NetError::Stats(format!(
                    "{key}: no `stats.{k}` (built without the zenoh feature `stats`?)"
                ))
            })
        };
        return Ok(WireStats {
            tx_bytes: read("tx_bytes")?,
            rx_bytes: read("rx_bytes")?,
        });
    }
    Err(NetError::Stats(format!("{key}: no reply")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configs_build_and_bad_cfg_is_an_error() {
        let a = NetSettings {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            cfg: vec!["transport/unicast/lowlatency:false".into()],
            ..NetSettings::default()
        };
        assert!(a.client_config().is_ok());
        assert!(a.router_config().is_ok());
        let bad = NetSettings {
            cfg: vec!["no-colon".into()],
            ..NetSettings::default()
        };
        assert!(bad.client_config().is_err());
    }
}
